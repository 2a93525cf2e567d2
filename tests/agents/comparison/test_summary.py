"""The summary tables: one seed prints its value alone, never a degenerate interval; arms by
their readable names."""

from __future__ import annotations

from agents.comparison.summary import TABLE, format_table, paper_table
from agents.training.arms import ARM_LABELS
from tests.agents.comparison.test_plots import summary


def test_one_seed_tables_print_no_degenerate_interval() -> None:
    headers, rows = paper_table(summary(1))
    col = headers.index("return [95% CI]")
    assert rows[0][col] == "-9.45 (1 seed, no interval)" and "[" not in rows[0][col]
    assert rows[0][0] == ARM_LABELS["unshielded"]
    _, rows = paper_table(summary(2))
    assert rows[0][col] == "-9.45 [-9.95, -8.95]"
    for n, sign in ((1, False), (2, True)):
        s = summary(n)
        for e in s["arms"].values():
            e["mean"] = {k: 1.0 for k, _, _ in TABLE}
            e["std"] = {k: 0.0 for k, _, _ in TABLE}
        _, rows = format_table(s)
        assert all(("±" in cell) == sign for cell in rows[0][2:])
