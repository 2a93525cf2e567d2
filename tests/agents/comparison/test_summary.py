"""The summary tables: one seed prints its value alone, never a degenerate interval."""

from __future__ import annotations

from agents.comparison.summary import TABLE, format_table, paper_table
from tests.agents.comparison.test_plots import summary


def test_one_seed_tables_print_no_degenerate_interval() -> None:
    _, rows = paper_table(summary(1))
    assert rows[0][2] == "-9.45 (1 seed, no interval)" and "[" not in rows[0][2]
    _, rows = paper_table(summary(2))
    assert rows[0][2] == "-9.45 [-9.95, -8.95]"
    for n, sign in ((1, False), (2, True)):
        s = summary(n)
        for e in s["arms"].values():
            e["mean"] = {k: 1.0 for k, _, _ in TABLE}
            e["std"] = {k: 0.0 for k, _, _ in TABLE}
        _, rows = format_table(s)
        assert all(("±" in cell) == sign for cell in rows[0][2:])
