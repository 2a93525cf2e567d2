"""The PI benchmark: the tracker's law, and rows comparing it with the safe optimum."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from benchmarks import bench_pi, rows, runner


def _obs(y: float, ref: float) -> np.ndarray:
    obs = np.zeros(6, dtype=np.float32)
    obs[0], obs[2] = y, ref
    obs[3:] = 9.0  # the preview must not matter
    return obs


def test_the_tracker_is_the_stated_pi_law_with_anti_windup() -> None:
    pi = bench_pi.PITracker.for_env(gym.make("SafeExo-v0"))
    assert (pi.dt, pi.ff, pi.kp, pi.ki, pi.ref_clip) == (0.02, 1.0 / 1.2, 10.0, 10.0, 0.95)
    # small error: unsaturated, the integral advances by e dt every step
    a1 = pi(_obs(0.5, 0.51))[0]
    assert a1 == pytest.approx(0.51 / 1.2 + 10 * 0.01 + 10 * 0.01 * 0.02, rel=1e-6)
    a2 = pi(_obs(0.5, 0.51))[0]
    assert a2 == pytest.approx(0.51 / 1.2 + 10 * 0.01 + 10 * 2 * 0.01 * 0.02, rel=1e-6)
    # a large error saturates the action and freezes the integral
    assert pi(_obs(0.0, 0.9))[0] == 1.0
    assert pi.integral == pytest.approx(2 * 0.01 * 0.02)
    pi.reset()
    assert pi.integral == 0.0
    # a reference beyond the clip is tracked at the clip: zero error at y = 0.95
    assert pi(_obs(0.95, 1.3))[0] == pytest.approx(0.95 / 1.2, rel=1e-6)
    assert pi(_obs(-0.95, -1.3))[0] == pytest.approx(-0.95 / 1.2, rel=1e-6)


def test_rows_compare_both_arms_with_the_certified_optimum() -> None:
    result = bench_pi.run(seeds=[10_002], env_kwargs={"max_episode_steps": 400})
    assert json.loads(json.dumps(result)) is not None  # JSON data throughout
    arms, oracles = result["arms"], result["oracles"]
    best = oracles["clairvoyant_certified"]["eval_return_mean"]
    assert best <= oracles["clairvoyant"]["eval_return_mean"] + 1e-6
    assert arms["unshielded"]["backup_rate"] is None
    for name, (_, kw) in bench_pi.SHIELD_OPTIONS.items():
        if kw is None:
            continue
        shielded = arms[name]
        assert shielded["violating_steps"] == 0 and shielded["cost"] == 0.0, name
        assert 0.0 <= shielded["backup_rate"] <= 1.0
        # a shielded PI is a safe policy inside Ω_c: it cannot beat the optimum
        assert shielded["return_mean"] <= best + 1e-6, name
        assert shielded["loss_ratio"] >= 1.0 - 1e-6, name
    table = rows.generic_rows("pi", result)
    labels = [label for label, _ in bench_pi.SHIELD_OPTIONS.values()]
    assert [r["a_label"] for r in table] == [*labels, "certified"]
    for row, arm in zip(table, bench_pi.SHIELD_OPTIONS, strict=False):
        assert row["b"] == best and row["a"] == arms[arm]["return_mean"]
        assert row["ratio"] == pytest.approx(arms[arm]["loss_ratio"])
    assert table[-1]["ratio"] >= 1.0 - 1e-9  # the certified optimum loses at least as much


def test_the_runner_runs_it_as_a_suite(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_pi, "QUICK_EPISODES", 1)
    suite = runner.Suite("pi", "benchmarks.bench_pi", "run", "PI vs the clairvoyant optimum")
    entry = runner.run_suite(suite, quick=True)
    assert entry["status"] == "ok", entry.get("traceback")
    assert entry["result"]["seeds"] == [10_000]
    n_rows = len(bench_pi.SHIELD_OPTIONS) + 1
    assert len(entry["rows"]) == n_rows and all(r["suite"] == "pi" for r in entry["rows"])
