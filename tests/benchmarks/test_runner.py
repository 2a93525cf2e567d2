"""``python -m benchmarks``: files, schema, failure handling. No assertions on speed."""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from benchmarks import bench_shield, runner
from benchmarks.__main__ import main

# Tiny blocks: these tests check the plumbing, the real figures come from `python -m benchmarks`.
TINY = bench_shield.Settings(block=40, repeats=2, vector_env_steps=64, max_vector_block=20)


@pytest.fixture(autouse=True)
def tiny_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_shield, "QUICK", TINY)


def _load(out: Path) -> tuple[dict[str, Any], str]:
    report = json.loads((out / "benchmarks.json").read_text(encoding="utf-8"))
    return report, (out / "benchmarks.md").read_text(encoding="utf-8")


def _positive(x: Any) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0.0


def test_quick_shield_run_writes_json_and_markdown(tmp_path: Path) -> None:
    status = main(["--quick", "--only", "shield", "--out", str(tmp_path)])
    assert status == 0
    report, md = _load(tmp_path)
    assert {
        "schema_version",
        "command",
        "quick",
        "note",
        "machine",
        "suites",
        "table",
        "failed",
        "total_seconds",
    } <= set(report)
    assert report["quick"] is True and report["failed"] == []
    assert list(report["suites"]) == ["shield"]
    assert "noisy" in report["note"]

    machine = report["machine"]
    assert machine["python"] == platform.python_version()
    assert machine["numpy"] == np.__version__
    assert machine["nproc"] == os.cpu_count()
    assert machine["cpu_model"]
    assert machine["date"]

    entry = report["suites"]["shield"]
    assert entry["status"] == "ok" and entry["error"] is None
    res = entry["result"]
    for figures in (res, res["wall"]):
        un, sh = figures["unshielded_us_per_step"], figures["shielded_us_per_step"]
        assert _positive(un) and _positive(sh)
        assert figures["ratio"] == pytest.approx(sh / un, rel=1e-12)
        assert figures["added_us_per_step"] == pytest.approx(sh - un, rel=1e-12)
        pend = figures["pendulum_us_per_step"]
        assert _positive(pend)
        assert figures["ratio_to_pendulum"] == pytest.approx(sh / pend, rel=1e-12)
    # Medians of the per-block samples, each arm measured in every repeat.
    for arm in ("pendulum", "unshielded", "shielded"):
        samples = res["samples_us"]["cpu"][arm]
        assert len(samples) == TINY.repeats and all(_positive(x) for x in samples)
        assert res[f"{arm}_us_per_step"] == pytest.approx(float(np.median(samples)))
    assert res["meets_goal"] == (res["ratio_to_pendulum"] <= res["ratio_goal"])

    row, reuse_row = report["table"]
    assert row["suite"] == reuse_row["suite"] == "shield"
    assert row["a"] == res["shielded_us_per_step"] and row["b"] == res["pendulum_us_per_step"]
    assert row["ratio"] == pytest.approx(row["a"] / row["b"], rel=1e-12)
    reuse = res["third_order"]  # the "shield your own env" example, measured alike
    assert (reuse_row["a"], reuse_row["b"]) == (
        reuse["shielded_us_per_step"],
        reuse["unshielded_us_per_step"],
    )
    assert len(reuse["samples_us"]["cpu"]["shielded"]) == TINY.repeats
    assert reuse["meets_goal"] == (reuse["ratio"] <= reuse["ratio_goal"])

    assert "| benchmark | measurement | A | B | A / B | goal | note |" in md
    assert f"{row['ratio']:.3g}×" in md
    assert "noisy" in md and report["command"] in md
    # Written through temporary files that were renamed away.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["benchmarks.json", "benchmarks.md"]


def test_vector_rows_have_one_entry_per_size_with_consistent_ratios(tmp_path: Path) -> None:
    assert main(["--quick", "--only", "vector", "--out", str(tmp_path)]) == 0
    report, _ = _load(tmp_path)
    cases = report["suites"]["vector"]["result"]["cases"]
    assert [c["num_envs"] for c in cases] == list(bench_shield.VECTOR_SIZES)
    for c, row in zip(cases, report["table"], strict=True):
        env, sh = c["env_us_per_env_step"], c["shield_us_per_env_step"]
        assert _positive(env) and _positive(sh)
        assert c["added_us_per_env_step"] == pytest.approx(sh - env, rel=1e-12)
        assert row["ratio"] == pytest.approx(sh / env, rel=1e-12)
    goal = report["suites"]["vector"]["result"]["goal"]
    at_goal = next(c for c in cases if c["num_envs"] == bench_shield.VECTOR_GOAL_N)
    assert goal["added_us_per_env_step"] == at_goal["added_us_per_env_step"]
    assert [r["goal"] is not None for r in report["table"]] == [
        n == bench_shield.VECTOR_GOAL_N for n in bench_shield.VECTOR_SIZES
    ]


def test_a_failing_suite_is_recorded_and_the_next_still_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def boom(quick: bool = False) -> dict[str, Any]:
        raise RuntimeError("deliberate failure in run_single")

    monkeypatch.setattr(bench_shield, "run_single", boom)
    # "shield" runs before "vector" in SUITES order whatever the --only order.
    status = main(["--quick", "--only", "vector", "shield", "--out", str(tmp_path)])
    assert status != 0
    report, md = _load(tmp_path)
    assert list(report["suites"]) == ["shield", "vector"]
    failed = report["suites"]["shield"]
    assert failed["status"] == "error"
    assert failed["error"] == "RuntimeError: deliberate failure in run_single"
    assert "deliberate failure" in failed["traceback"]
    assert "result" not in failed
    assert report["suites"]["vector"]["status"] == "ok"
    assert report["failed"] == ["shield"]
    assert {r["suite"] for r in report["table"]} == {"vector"}
    assert "**error**: RuntimeError: deliberate failure in run_single" in md


def test_missing_module_and_bad_result_are_failures(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(bench_shield, "run_single", lambda quick=False: [1.0, 2.0])
    suites = {
        "ghost": runner.Suite("ghost", "benchmarks.bench_does_not_exist", "run", "absent"),
        "shield": runner.SUITES["shield"],
    }
    monkeypatch.setattr(runner, "SUITES", suites)
    status = main(["--quick", "--out", str(tmp_path)])
    assert status == 1
    report, _ = _load(tmp_path)
    assert report["suites"]["ghost"]["status"] == "missing"
    assert "benchmarks.bench_does_not_exist" in report["suites"]["ghost"]["error"]
    assert report["suites"]["shield"]["status"] == "error"
    assert "returned list, expected a dict" in report["suites"]["shield"]["error"]
    assert report["failed"] == ["ghost", "shield"]
    # off a terminal: a line per finished suite with done/total, rate and ETA, then the total
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("[benchmarks]")]
    assert lines[0].startswith("[benchmarks] ghost missing in ")
    assert "; 1/2 suites (50%), " in lines[0] and "ETA" in lines[0]
    assert "; 2/2 suites (100%), " in lines[1]
    assert lines[-1].startswith("[benchmarks] done: 2/2 suites in ")


def test_a_result_json_cannot_hold_fails_its_suite_not_the_report(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(bench_shield, "run_single", lambda quick=False: {"x": object()})
    status = main(["--quick", "--only", "shield", "vector", "--out", str(tmp_path)])
    assert status == 1
    report, _ = _load(tmp_path)
    assert report["suites"]["shield"]["status"] == "error"
    assert "cannot convert a value of type object" in report["suites"]["shield"]["error"]
    assert report["suites"]["vector"]["status"] == "ok"
