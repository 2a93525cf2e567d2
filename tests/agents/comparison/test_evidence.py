"""The headline evidence from hand-made evaluations: each arm's figures (means, Student-t
intervals over seeds of the per-seed means, loss ratio to the certified optimum on the same
episodes), the anchors, and the pairs compared on the seeds they share."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from agents.comparison.evidence import comparisons, evaluations_by_arm, headline
from agents.training.arms import ARM_LABELS, DEPLOY_ARM


def evaluation(base: int, returns: list[float], costs: list[float]) -> dict:
    episodes = [{"task_return": r, "cost": c} for r, c in zip(returns, costs, strict=True)]
    seeds = [base + i for i in range(len(returns))]
    return {"seeds": seeds, "per_episode": episodes, "intervention_rate": 0.01 * len(returns)}


def t_interval(values: list[float]) -> list[float]:
    sem = np.std(values, ddof=1) / np.sqrt(len(values))
    return list(scipy.stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=sem))


SHIELDED = {0: evaluation(100, [-5.0, -7.0], [0, 0]), 1: evaluation(102, [-6.0, -6.0], [0, 0])}
PLAIN = {0: evaluation(100, [-4.0, -5.0], [3, 0]), 1: evaluation(102, [-4.0, -3.0], [0, 0])}
ORACLES = {
    "clairvoyant_certified": {
        "eval_return_mean": -2.5,
        "seeds": [100, 101, 102, 103],
        "per_seed": [-2.0, -3.0, -2.0, -3.0],
    }
}


def test_arm_figures_are_means_over_seeds_with_t_intervals() -> None:
    out = headline({"shielded": SHIELDED, "unshielded": PLAIN}, ORACLES)
    s, u = out["arms"]["shielded"], out["arms"]["unshielded"]
    assert s["label"] == ARM_LABELS["shielded"] and s["eval_episodes_per_run"] == 2
    assert s["eval_return_mean"] == pytest.approx(-6.0)
    assert s["eval_return_ci95"] == pytest.approx([-6.0, -6.0])  # both seeds' means are -6
    assert u["eval_return_mean"] == pytest.approx(-4.0)
    assert u["eval_return_ci95"] == pytest.approx(t_interval([-4.5, -3.5]))
    assert u["eval_cost_per_episode_mean"] == pytest.approx(0.75)
    assert u["failure_rate"] == pytest.approx(0.25)  # one episode of four has cost > 0
    lo, hi = u["failure_rate_ci95"]
    assert 0.0 <= lo <= 0.25 <= hi <= 1.0
    # the loss ratio: the arm's mean return over the optimum's on the same episodes
    assert s["loss_ratio"] == pytest.approx(-6.0 / -2.5)
    assert u["loss_ratio"] == pytest.approx(-4.0 / -2.5)
    assert out["anchors"]["clairvoyant_certified"]["eval_return_mean"] == -2.5
    assert "no causal policy" in out["anchors"]["clairvoyant_certified"]["note"]


def test_a_missing_optimum_leaves_the_loss_ratio_out() -> None:
    partial = {"clairvoyant_certified": {**ORACLES["clairvoyant_certified"]}}
    partial["clairvoyant_certified"]["seeds"] = [100, 101, 102, 999]
    out = headline({"shielded": SHIELDED}, partial)
    assert out["arms"]["shielded"]["loss_ratio"] is None
    assert out["arms"]["shielded"]["loss_ratio_ci95"] is None


def test_pairs_are_compared_on_the_seeds_they_share_cell_by_cell() -> None:
    anchor = {0: evaluation(100, [-6.0, -6.0], [0, 0])}
    out = headline({"shielded": SHIELDED, "unshielded": PLAIN}, ORACLES, anchor)
    pair = out["pairwise"]["shielded vs unshielded"]
    assert pair["seeds"] == [0, 1]
    assert pair["eval_return"]["mean"] == pytest.approx(-2.0)
    assert pair["eval_return"]["ci95"] == pytest.approx(t_interval([-1.5, -2.5]))
    assert pair["eval_return"]["probability_of_improvement"] == 0.0  # lower return on both
    assert pair["eval_cost_per_episode"]["probability_of_improvement"] == 0.75
    # the PI anchor has seed 0 only: compared there, with no interval
    assert out["pairwise"]["shielded vs pi_shielded"]["seeds"] == [0]
    assert out["pairwise"]["shielded vs pi_shielded"]["eval_return"]["ci95"] is None
    assert out["anchors"]["pi_shielded"]["eval_return_mean"] == -6.0
    assert out["anchors"]["pi_shielded"]["mean"]["eval_intervention_rate"] == pytest.approx(0.02)
    assert "pi_shielded" not in out["arms"]


def test_which_pairs_and_which_evaluation_each_arm_reads() -> None:
    rows = ["unshielded", "shielded", "ppo_lag", DEPLOY_ARM, "pi_shielded"]
    assert comparisons(rows) == [
        ("shielded", "unshielded"),
        ("shielded", "ppo_lag"),
        ("shielded", DEPLOY_ARM),
        ("shielded", "pi_shielded"),
        (DEPLOY_ARM, "unshielded"),
    ]
    assert comparisons(["unshielded"]) == []
    results = [
        {"arm": "unshielded", "seed": 0, "eval": PLAIN[0], "eval_deployed_shielded": SHIELDED[0]},
        {"arm": "penalty", "seed": 0, "eval": PLAIN[0]},
    ]
    got = evaluations_by_arm(results, ["unshielded"])
    assert got == {"unshielded": {0: PLAIN[0]}, DEPLOY_ARM: {0: SHIELDED[0]}}
