"""The verify throughput suite reports what one real verification run measured."""

from __future__ import annotations

import pytest

from benchmarks import bench_verify


def test_the_row_is_the_runs_own_throughput(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {}
    real = bench_verify.run_verify

    def small(*args, **kwargs):
        calls.update(kwargs)
        kwargs["episodes"] = 8  # a real run, only shorter
        return real(*args, **kwargs)

    monkeypatch.setattr(bench_verify, "run_verify", small)
    result = bench_verify.run(quick=True)
    (row,) = result["rows"]
    assert calls["select"] == bench_verify.SCENARIO and calls["steps"] == 1000
    assert result["passed"] and result["shielded_steps"] == 8 * 1000
    assert row["a"] == result["shielded_steps_per_second"] > 0.0
    assert row["b"] == bench_verify.GOAL_STEPS_PER_S
    assert row["meets_goal"] == (row["a"] >= row["b"])
