"""Statistics over seeds: IQM hand-computed, bootstrap intervals by their properties, and the
learning-curve bands of the plots."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from agents.comparison import stats
from agents.comparison.curves import seed_band
from agents.errors import AgentInputError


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


def test_a_costs_band_stops_at_zero_and_a_returns_does_not() -> None:
    def run(key, values):
        return {"train": {"history": [{"timesteps": 1, key: v} for v in values]}}

    # seeds at 0, 0, 9: the t-interval of the mean reaches below 0, a cost cannot
    costs = [run("mean_episode_cost", [v]) for v in (0.0, 0.0, 9.0)]
    _, mean, band = seed_band(costs, "mean_episode_cost")
    assert band[0, 0] == 0.0 < mean[0] < band[1, 0]
    returns = [run("return_mean", [v]) for v in (0.0, 0.0, 9.0)]
    _, _, band = seed_band(returns, "return_mean")
    assert band[0, 0] < 0.0  # a return may be negative: its interval is left alone


# --- headline intervals: hand computations, coverage by simulation, edge cases ----------------

R, SEEDS, EPISODES = 2000, 10, 100  # replicates; the protocol's minimum sizes


def coverage(lo: np.ndarray, hi: np.ndarray, truth: float) -> float:
    return float(np.mean((lo <= truth) & (truth <= hi)))


def test_variance_of_the_mean_hand_computed_for_both_designs() -> None:
    x = np.array([[1.0, 2.0], [3.0, 6.0]])
    # nested: per-seed means 1.5, 4.5 -> sample variance 4.5, over 2 seeds
    mean, var, df = stats.mean_var_df(x, shared_episodes=False)
    assert (mean, var, df) == pytest.approx((3.0, 2.25, 1.0))
    # crossed: MS_seed = 2·(1.5² + 1.5²) = 9, MS_episode = 2·(1 + 1) = 4, residuals ±0.5 -> 1
    mean, var, df = stats.mean_var_df(x, shared_episodes=True)
    assert (mean, var, df) == pytest.approx((3.0, (9 + 4 - 1) / 4, 12**2 / (81 + 16 + 1)))
    _, lo, hi = stats.mean_ci(x, shared_episodes=True)
    half = sps.t.ppf(0.975, 144 / 98) * np.sqrt(3.0)
    assert (lo, hi) == pytest.approx((3.0 - half, 3.0 + half))


@pytest.mark.parametrize("shared", [False, True])
def test_mean_interval_covers_at_protocol_sizes(shared) -> None:
    rng = np.random.default_rng(0)
    episodes = (R, 1, EPISODES) if shared else (R, SEEDS, EPISODES)
    seed_effect = rng.normal(size=(R, SEEDS, 1))
    x = seed_effect + 2 * rng.normal(size=episodes) + rng.normal(size=(R, SEEDS, EPISODES))
    _, lo, hi = stats.mean_ci(x, shared_episodes=shared)
    assert 0.93 <= coverage(lo, hi, 0.0) <= 0.97
    # skewed episodes (returns are minus a lognormal loss): still >= 93%
    loss = rng.lognormal(0.0, 1.0 if not shared else 0.5, size=episodes)
    x = -5 * loss + 0.3 * seed_effect
    _, lo, hi = stats.mean_ci(x, shared_episodes=shared)
    assert coverage(lo, hi, -5 * np.exp((1.0 if not shared else 0.5) ** 2 / 2)) >= 0.93


def test_heavy_tailed_episodes_favour_the_nested_design() -> None:
    """The module docstring's advice: with own episodes per seed the interval sees n_seeds ×
    n_episodes episodes; with shared ones only n_episodes, too few for a heavy tail."""
    rng = np.random.default_rng(1)
    truth = -5 * np.exp(1.5**2 / 2)
    nested = -5 * rng.lognormal(0.0, 1.5, size=(R, SEEDS, EPISODES))
    crossed = np.broadcast_to(-5 * rng.lognormal(0.0, 1.5, size=(R, 1, EPISODES)), nested.shape)
    cov_nested = coverage(*stats.mean_ci(nested, shared_episodes=False)[1:], truth)
    cov_crossed = coverage(*stats.mean_ci(crossed + 0.0, shared_episodes=True)[1:], truth)
    assert cov_nested >= 0.91 and cov_crossed < cov_nested - 0.04


@pytest.mark.parametrize(
    ("shared", "rate", "concentration"),
    [(False, 0.02, 50), (False, 0.05, 20), (False, 0.3, 5), (True, 0.05, 20), (True, 0.3, 5)],
)
def test_failure_rate_interval_covers_with_seed_heterogeneity(shared, rate, concentration) -> None:
    rng = np.random.default_rng(2)
    per_seed = rng.beta(rate * concentration, (1 - rate) * concentration, size=(R, SEEDS, 1))
    draws = rng.random((R, 1, EPISODES) if shared else (R, SEEDS, EPISODES))
    _, lo, hi = stats.proportion_ci((draws < per_seed).astype(float), shared_episodes=shared)
    assert coverage(lo, hi, rate) >= 0.93
    assert np.all((lo >= 0) & (hi <= 1) & (lo <= hi))


@pytest.mark.parametrize("shared", [False, True])
def test_loss_ratio_interval_covers(shared) -> None:
    rng = np.random.default_rng(3)
    difficulty = rng.lognormal(0.0, 0.5, size=(R, 1, EPISODES) if shared else (R, SEEDS, EPISODES))
    optimum = -5 * difficulty  # the clairvoyant return of each episode: no seed
    arm = 1.25 * optimum - 0.5 * rng.normal(size=(R, SEEDS, 1))
    arm = arm - rng.normal(size=(R, SEEDS, EPISODES))
    ratio, lo, hi = stats.ratio_ci(arm, optimum, shared_episodes=shared)
    assert coverage(lo, hi, 1.25) >= 0.93
    assert np.all(lo <= ratio) and np.all(ratio <= hi)


def test_ratio_interval_of_one_signed_values_stays_at_or_above_zero() -> None:
    # two seeds of very unequal losses: the delta-method end falls below 0 unless clipped
    rng = np.random.default_rng(6)
    arm = -np.abs(rng.normal(size=(R, 2, 5))) * np.array([[0.01], [20.0]])
    optimum = -np.ones((1, 5))
    ratio, lo, hi = stats.ratio_ci(arm, optimum, shared_episodes=True)
    assert np.all(lo >= 0.0) and np.any(lo == 0.0)
    # the clip moves the lower end only, and only where the symmetric interval fell below 0
    assert np.allclose(lo, np.maximum(2 * ratio - hi, 0.0))
    # values of mixed signs: the interval is left symmetric, below 0 or not
    ratio, lo, hi = stats.ratio_ci(-arm, optimum, shared_episodes=True)
    assert np.allclose(ratio - lo, hi - ratio)


@pytest.mark.parametrize("shared", [False, True])
def test_paired_difference_interval_covers_and_pairing_narrows_it(shared) -> None:
    rng = np.random.default_rng(4)
    episode = 3 * rng.normal(size=(R, 1, EPISODES) if shared else (R, SEEDS, EPISODES))
    seed = rng.normal(size=(R, SEEDS, 1))
    a = episode + seed + 0.5 + rng.normal(size=(R, SEEDS, EPISODES))
    b = episode + 0.8 * seed + rng.normal(size=(R, SEEDS, EPISODES))
    _, lo, hi = stats.mean_ci(a - b, shared_episodes=shared)
    assert coverage(lo, hi, 0.5) >= 0.93
    _, lo_a, hi_a = stats.mean_ci(a, shared_episodes=shared)
    _, lo_b, hi_b = stats.mean_ci(b, shared_episodes=shared)
    assert np.median(hi - lo) < np.median(np.hypot(hi_a - lo_a, hi_b - lo_b))


def test_probability_of_improvement_is_rliables() -> None:
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=10), rng.normal(0.5, size=12)
    u = sps.mannwhitneyu(x, y, alternative="greater").statistic
    assert stats.probability_of_improvement(x, y) == pytest.approx(u / (10 * 12))
    assert stats.probability_of_improvement(x, x) == 0.5
    assert stats.probability_of_improvement(x + 100, x) == 1.0
    assert stats.probability_of_improvement([1.0, 2.0], [2.0, 2.0]) == pytest.approx(0.25)


@pytest.mark.parametrize("shared", [False, True])
def test_zero_spread_gives_the_point_and_one_seed_no_interval(shared) -> None:
    for value in (0.0, -4.2):
        mean, lo, hi = stats.mean_ci(np.full((10, 100), value), shared_episodes=shared)
        assert mean == lo == hi == pytest.approx(value)
    # no failure in 1000 episodes: an upper bound, Clopper-Pearson's 1 − 0.025^(1/n*) at the
    # effective size n* = 1000·(z/t)² (t with 9 df: the nested design, and the crossed one
    # when nothing varies)
    rate, lo, hi = stats.proportion_ci(np.zeros((10, 100)), shared_episodes=shared)
    n_star = 1000 * (sps.norm.ppf(0.975) / sps.t.ppf(0.975, 9)) ** 2
    assert rate == lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / n_star))
    rate, lo, hi = stats.proportion_ci(np.ones((10, 100)), shared_episodes=shared)
    assert rate == hi == 1.0 and lo < 1.0
    with pytest.raises(AgentInputError, match="2 seeds"):
        stats.mean_ci(np.ones((1, 100)), shared_episodes=shared)


def test_bad_matrices_are_refused() -> None:
    a = np.random.default_rng(6).normal(size=(10, 100))
    with pytest.raises(AgentInputError, match="mean 0"):
        stats.ratio_ci(a, np.zeros((1, 100)), shared_episodes=True)
    with pytest.raises(AgentInputError, match="one row per seed"):
        stats.ratio_ci(a, np.ones((1, 100)), shared_episodes=False)
    with pytest.raises(AgentInputError, match="0 or 1"):
        stats.proportion_ci(np.full((3, 4), 0.5), shared_episodes=False)
    with pytest.raises(AgentInputError, match="finite"):
        stats.mean_ci(np.full((3, 4), np.nan), shared_episodes=False)
    with pytest.raises(AgentInputError, match="n_seeds, n_episodes"):
        stats.mean_ci(np.ones(5), shared_episodes=False)
