"""Tests of benchmarks.bench_lanes: its rows, and its refusal to time two kinds that disagree."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import bench_lanes


def test_quick_run_gives_one_row_per_measurement_with_both_figures() -> None:
    result = bench_lanes.run(quick=True)
    rows = result["rows"]
    assert [r["suite"] for r in rows] == ["lanes"] * (len(bench_lanes.SIZES) + 1)
    for row in rows:
        assert row["a"] > 0.0 and row["b"] > 0.0
        assert row["ratio"] == pytest.approx(row["a"] / row["b"])
        assert row["meets_goal"] == (row["a"] < bench_lanes.RATIO_GOAL * row["b"])
    assert set(result["figures"]) == {"multiply_32", "multiply_512", "pair_norm_64"}


def test_two_kinds_that_disagree_are_refused_before_timing() -> None:
    calls = []

    def timed() -> np.ndarray:
        calls.append(1)
        return np.zeros(2)

    with pytest.raises(AssertionError, match="different results"):
        bench_lanes._row("x", "µs", (timed, lambda: np.ones(2)), ("a", "b"), blocks=1)
    assert calls == [1]  # evaluated once for the check, never timed
