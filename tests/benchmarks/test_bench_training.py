"""The training-throughput suite: its pairing and order, its interval, and one real run."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import bench_training, rows


def test_median_ci_is_the_pair_of_order_statistics_of_the_binomial_rule() -> None:
    # n = 40: P(Bin(40, 1/2) <= 13) = 0.019 <= 0.025 < P(<= 14) = 0.040, so x_(14) and x_(27)
    assert bench_training.median_ci(list(range(40, 0, -1))) == (14, 27)
    assert bench_training.median_ci([3.0, 1.0, 2.0, 6.0, 5.0, 4.0]) == (1.0, 6.0)  # 1/64 tail
    assert bench_training.median_ci([2.0, 1.0, 3.0]) == (1.0, 3.0)  # too few: the range
    assert bench_training.median_ci([7.0]) == (7.0, 7.0)


def test_median_ci_covers_the_median_at_least_as_often_as_it_says() -> None:
    rng = np.random.default_rng(0)
    samples = rng.lognormal(0.0, 0.3, size=(4000, 40))  # median 1
    covered = [lo <= 1.0 <= hi for lo, hi in map(bench_training.median_ci, samples)]
    assert 0.95 <= np.mean(covered) <= 0.975  # 0.962 exactly for n = 40


class _Closable:
    closed = False

    def close(self) -> None:
        self.closed = True


def test_pairs_run_back_to_back_in_alternating_order(monkeypatch: pytest.MonkeyPatch) -> None:
    """A machine whose speed changes from round to round: every pair still gives the shield's
    own ratio, because both runs of a pair see the same speed."""
    calls: list[tuple[str, str]] = []
    speed = [1.0, 0.4, 1.7, 0.6, 1.1, 0.3, 2.0, 0.8]
    made = []

    class Fake:
        def __init__(self, path: str, arm: str, seed: int) -> None:
            self.path, self.arm, self.steps, self.venv = path, arm, 2048, _Closable()
            made.append(self)

        def steps_per_s(self) -> float:
            calls.append((self.path, self.arm))
            k = max(len(calls) - 6, 0) // 5  # 5 warm-ups, then 5 runs a round
            base = 2000.0 if self.path == "vector" else 1000.0
            return base * speed[k] * {"shielded": 0.85, "bookkeeping": 0.98}.get(self.arm, 1.0)

    monkeypatch.setattr(bench_training, "_Trainer", Fake)
    result = bench_training.run(quick=True)
    n = bench_training.QUICK_ROUNDS
    forward = [
        ("vector", "unshielded"),
        ("vector", "shielded"),
        ("vector", "bookkeeping"),
        ("dummy", "unshielded"),
        ("dummy", "shielded"),
    ]
    assert calls[:5] == forward  # warm-ups
    for i in range(n):
        assert calls[5 + 5 * i : 10 + 5 * i] == (forward if i % 2 == 0 else forward[::-1])
    assert result["rounds"] == n and len(result["pair_ratios"]["vector"]) == n
    assert result["pair_ratios"]["vector"] == pytest.approx([0.85] * n)
    assert result["ratio_shielded_over_unshielded"] == pytest.approx(0.85)  # < RATIO_GOAL
    assert result["ratio_ci95"] == pytest.approx([0.85, 0.85])
    assert result["speedup_vector_over_dummy"]["shielded"] == pytest.approx(2.0)
    assert result["ratio_bookkeeping_over_unshielded"] == pytest.approx(0.98)
    assert result["meets_goal"] is False and result["ci95_above_goal"] is False
    assert all(t.venv.closed for t in made)
    [goal_row, *_] = rows.training_rows(result)
    assert goal_row["ratio"] == result["ratio_shielded_over_unshielded"]
    assert f"median of {n} back-to-back pairs" in goal_row["note"]
    assert goal_row["meets_goal"] is False
    floor = rows.training_rows(result)[1]
    assert "bookkeeping alone" in floor["what"] and floor["ratio"] == pytest.approx(0.98)


def test_the_bookkeeping_arm_passes_every_action_and_reports_the_whole_schema() -> None:
    """The reference arm: the shielded stack, its shield doing no arithmetic (the applied
    actions are the proposals even where the real shield would step in)."""
    from shields.logic import INFO_KEYS

    trainer = bench_training._Trainer("vector", "bookkeeping", seed=0)
    venv = trainer.venv
    venv.reset()
    for _ in range(300):  # the largest force every step: the real shield would override
        venv.step_async(np.ones((venv.num_envs, 1), np.float32))
        _, _, _, infos = venv.step_wait()
        assert all(set(info["shield"]) == set(INFO_KEYS) for info in infos)
        assert not any(info["shield"]["overridden"] for info in infos)
    assert max(info["cost"] for info in infos) > 0.0  # unshielded in effect: it violates
    venv.close()


def test_a_real_run_times_one_rollout_and_its_update() -> None:
    trainer = bench_training._Trainer("vector", "unshielded", seed=0)
    assert trainer.steps == 16 * 128
    first = trainer.steps_per_s()
    assert trainer.model.num_timesteps == trainer.steps and first > 0.0
    watch = trainer.stopwatch
    assert watch.ended > watch.started > 0.0
    trainer.steps_per_s()
    assert trainer.model.num_timesteps == 2 * trainer.steps
    trainer.venv.close()
