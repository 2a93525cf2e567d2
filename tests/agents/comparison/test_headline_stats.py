"""The headline figures of an arm and the pairwise comparisons: the summary keys they fill,
hand-computed values, one seed without an interval, all-zero costs, and refusals."""

from __future__ import annotations

import numpy as np
import pytest

from agents.comparison import headline_stats as hs
from agents.comparison import stats
from agents.errors import AgentInputError


def test_one_seed_gives_no_interval_and_says_so() -> None:
    x = np.array([[1.0, 2.0, 3.0]])
    for kind, ref in (("mean", None), ("proportion", None), ("ratio", x * 2)):
        values = (x > 1).astype(float) if kind == "proportion" else x
        d = hs.describe_figure(values, shared_episodes=True, kind=kind, reference=ref)
        assert d["ci95"] is None and d["note"] == stats.ONE_SEED
    d = hs.describe_figure(x, shared_episodes=False, kind="ratio", reference=2 * x)
    assert d["mean"] == pytest.approx(0.5)
    figures = hs.arm_figures(-x, np.zeros_like(x), shared_episodes=True)
    assert figures["eval_return_ci95"] is None and figures["n_seeds"] == 1


@pytest.mark.parametrize("shared", [False, True])
def test_arm_figures_fill_the_summary_keys(shared) -> None:
    rng = np.random.default_rng(0)
    returns = -5 + rng.normal(size=(10, 100))
    costs = np.where(rng.random((10, 100)) < 0.1, 3.0, 0.0)
    reference = np.full((1, 100) if shared else (10, 100), -4.0)  # the optimum per episode
    f = hs.arm_figures(returns, costs, shared_episodes=shared, reference_returns=reference)
    assert f["n_seeds"] == 10 and f["eval_episodes_per_run"] == 100
    assert f["eval_return_mean"] == pytest.approx(returns.mean())
    assert f["eval_cost_per_episode_mean"] == pytest.approx(costs.mean())
    assert f["failure_rate"] == pytest.approx(np.mean(costs > 0))
    assert f["loss_ratio"] == pytest.approx(returns.mean() / -4.0)
    for key in ("eval_return", "eval_cost_per_episode", "failure_rate", "loss_ratio"):
        mean = f[key if key in ("failure_rate", "loss_ratio") else f"{key}_mean"]
        lo, hi = f[f"{key}_ci95"]
        assert lo < mean < hi
        assert f["intervals"][key]["method"]
    assert hs.arm_figures(returns, costs, shared_episodes=shared)["loss_ratio_ci95"] is None


@pytest.mark.parametrize("shared", [False, True])
def test_all_zero_costs_give_a_zero_cost_and_an_upper_bound_on_failures(shared) -> None:
    returns = np.random.default_rng(1).normal(size=(10, 100))
    f = hs.arm_figures(returns, np.zeros((10, 100)), shared_episodes=shared)
    assert f["eval_cost_per_episode_mean"] == 0.0 and f["eval_cost_per_episode_ci95"] == [0, 0]
    assert f["intervals"]["eval_cost_per_episode"]["note"].startswith("zero spread")
    assert f["failure_rate"] == 0.0 and 0.0 < f["failure_rate_ci95"][1] < 0.01


def test_a_cost_interval_stays_at_or_above_zero_and_keeps_its_upper_end() -> None:
    costs = np.array([[0.0, 0.0], [50.0, 70.0]])  # two seeds far apart: t reaches below 0
    _mean, lo, hi = stats.mean_ci(costs, shared_episodes=False)
    assert lo < 0.0
    f = hs.arm_figures(-costs, costs, shared_episodes=False)
    assert f["eval_cost_per_episode_ci95"] == [0.0, pytest.approx(hi)]
    assert f["intervals"]["eval_cost_per_episode"]["method"].endswith("clipped at 0")
    assert f["eval_return_ci95"][1] > 0.0  # a return has no such bound: left as it is


def test_pairwise_differences_and_their_direction() -> None:
    rng = np.random.default_rng(2)
    episode = rng.normal(size=(1, 100)) * 3
    a_ret, b_ret = episode + 1.0 + rng.normal(size=(10, 100)), episode + rng.normal(size=(10, 100))
    a_cost, b_cost = np.zeros((10, 100)), np.full((10, 100), 2.0)
    out = hs.pairwise_figures(
        {"shielded": (a_ret, a_cost), "ppo_lag": (b_ret, b_cost)},
        [("shielded", "ppo_lag")],
        shared_episodes=True,
    )
    pair = out["shielded vs ppo_lag"]
    ret = pair["eval_return"]
    assert ret["mean"] == pytest.approx((a_ret - b_ret).mean())
    assert ret["ci95"][0] > 0 and ret["probability_of_improvement"] > 0.9
    cost = pair["eval_cost_per_episode"]
    assert cost["mean"] == -2.0 and cost["ci95"] == [-2.0, -2.0]
    assert cost["probability_of_improvement"] == 1.0  # lower cost is the improvement
    with pytest.raises(AgentInputError, match="unknown arms"):
        hs.pairwise_figures({"a": (a_ret, a_cost)}, [("a", "b")], shared_episodes=True)


def test_paired_difference_of_identical_arms_and_bad_input() -> None:
    a = np.random.default_rng(6).normal(size=(10, 100))
    d = hs.paired_difference(a, a.copy(), shared_episodes=True)
    assert d["mean"] == 0.0 and d["ci95"] == [0.0, 0.0]
    assert d["probability_of_improvement"] == 0.5 and d["method"].startswith("paired")
    with pytest.raises(AgentInputError, match="same seeds"):
        hs.paired_difference(a, a[:, :50], shared_episodes=True)
    with pytest.raises(AgentInputError, match="kind"):
        hs.describe_figure(a, shared_episodes=True, kind="median")
    with pytest.raises(AgentInputError, match="reference"):
        hs.describe_figure(a, shared_episodes=True, kind="ratio")
    with pytest.raises(AgentInputError, match="mean 0"):
        hs.describe_figure(a[:1], shared_episodes=True, kind="ratio", reference=np.zeros((1, 100)))
    with pytest.raises(AgentInputError, match="differ in shape"):
        hs.arm_figures(a, a[:5], shared_episodes=True)
