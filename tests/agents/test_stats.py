"""Statistics over seeds: IQM hand-computed, bootstrap intervals by their properties, and the
learning-curve bands of the plots."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import stats
from agents.errors import AgentInputError
from agents.plots import seed_band


def test_iqm_hand_computed() -> None:
    assert stats.iqm([1, 2, 3, 4, 10]) == pytest.approx(3.0)  # mean of 2, 3, 4
    assert stats.iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)  # mean of 3..6
    assert stats.iqm([7.0]) == 7.0


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-100, 100, allow_nan=False), min_size=2, max_size=12))
def test_interval_brackets_the_mean_within_the_range(values) -> None:
    d = stats.describe(values)
    lo, hi = d["ci95"]
    tol = 1e-9 * (1 + max(abs(v) for v in values))
    assert min(values) - tol <= lo <= d["mean"] + tol
    assert d["mean"] - tol <= hi <= max(values) + tol
    assert d["mean"] == pytest.approx(float(np.mean(values)))
    assert d["n"] == len(values)


def test_interval_shrinks_with_more_seeds_and_is_reproducible() -> None:
    rng = np.random.default_rng(0)
    few, many = rng.normal(size=5), rng.normal(size=200)
    width = [np.diff(stats.bootstrap_ci(v))[0] for v in (few, many)]
    assert width[1] < width[0]
    assert stats.bootstrap_ci(few) == stats.bootstrap_ci(few)  # seeded resampling
    # the mean of 200 standard normals: the 95% interval is about ±1.96/sqrt(200)
    assert width[1] == pytest.approx(2 * 1.96 / np.sqrt(200), rel=0.2)
    assert stats.bootstrap_ci([3.0]) == (3.0, 3.0)
    assert stats.bootstrap_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)


def test_batched_intervals_equal_one_at_a_time() -> None:
    values = np.random.default_rng(1).normal(size=(6, 3))
    batched = stats.bootstrap_ci(values, n_resamples=500)
    for j in range(3):
        single = stats.bootstrap_ci(values[:, j], n_resamples=500)
        assert batched[:, j] == pytest.approx(single, abs=0.25)
        assert batched[0, j] <= values[:, j].mean() <= batched[1, j]


def test_bad_values_are_refused() -> None:
    with pytest.raises(AgentInputError, match="non-empty"):
        stats.describe([])
    with pytest.raises(AgentInputError, match="finite"):
        stats.describe([1.0, float("nan")])


def test_seed_band_aligns_rollouts_and_skips_missing_points() -> None:
    def run(values):
        return {
            "train": {
                "history": [
                    {"timesteps": 100 * (i + 1), "mean_episode_cost": v}
                    for i, v in enumerate(values)
                ]
            }
        }

    runs = [run([None, 2.0, 4.0]), run([None, 6.0, 8.0]), run([1.0, 4.0])]
    t, mean, band = seed_band(runs, "mean_episode_cost")
    assert t.tolist() == [200]  # step 100 lacks values, step 300 lacks the third seed
    assert mean.tolist() == [4.0]
    assert band[0, 0] <= 4.0 <= band[1, 0]
    assert seed_band([run([None])], "mean_episode_cost") is None
