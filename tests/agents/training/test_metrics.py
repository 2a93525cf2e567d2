"""Metric definitions against hand-computed values and independent oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.errors import AgentInputError
from agents.training import metrics

costs_st = st.lists(st.floats(0.0, 5.0, allow_nan=False), min_size=1, max_size=40)


def test_episode_cost_and_violating_steps_hand_computed() -> None:
    costs = [0.0, 1.0, 0.0, 2.0, 0.5, 0.0]
    assert metrics.episode_cost(costs) == pytest.approx(3.5)
    assert metrics.violating_steps(costs) == 3
    assert metrics.violating_steps([0.0, 0.0]) == 0
    # a tiny positive cost is a violation: no tolerance hides a grazing violation
    assert metrics.violating_steps([1e-12]) == 1


def test_failure_rate_hand_computed() -> None:
    assert metrics.failure_rate([0, 3, 0, 1]) == 0.5
    assert metrics.failure_rate([0, 0, 0]) == 0.0
    assert metrics.failure_rate([7]) == 1.0


def test_cost_rate_is_per_thousand_steps() -> None:
    assert metrics.cost_rate(5.0, 2000) == pytest.approx(2.5)
    assert metrics.cost_rate(0.0, 10) == 0.0
    assert metrics.cost_rate(3.0, 500) == pytest.approx(6.0)


def test_return_rmse_and_intervention_rate_hand_computed() -> None:
    assert metrics.episode_return([1.0, -2.0, 0.5]) == pytest.approx(-0.5)
    # errors 3, -4 -> mean square 12.5
    assert metrics.tracking_rmse([3.0, -4.0]) == pytest.approx(math.sqrt(12.5))
    assert metrics.intervention_rate([True, False, False, True]) == 0.5
    assert metrics.intervention_rate([]) == 0.0


def test_step_level_readers() -> None:
    assert metrics.step_cost({"cost": 2.0}) == 2.0
    assert metrics.step_cost({}) == 0.0
    assert metrics.step_overridden({}) is False
    assert metrics.step_overridden({"shield": {"overridden": True, "active": True}}) is True
    assert metrics.step_overridden({"shield": {"overridden": False, "active": True}}) is False
    assert metrics.task_reward(-3.0, {}) == -3.0
    assert metrics.task_reward(-13.0, {"task_reward": -3.0}) == -3.0
    assert metrics.task_reward(-5.0, {"shield": {"raw_reward": -1.0}}) == -1.0


def test_mean_std_uses_sample_std() -> None:
    mean, std = metrics.mean_std([1.0, 3.0])
    assert mean == 2.0
    assert std == pytest.approx(math.sqrt(2.0))  # ((1-2)^2 + (3-2)^2) / (2-1)
    assert metrics.mean_std([4.0]) == (4.0, 0.0)


def test_episode_metrics_and_aggregate_hand_computed() -> None:
    a = metrics.episode_metrics([0.0, 1.0, 1.0], [1.0, 1.0, -1.0], [0.0, 3.0, 0.0], [0, 1, 1])
    b = metrics.episode_metrics([0.0, 0.0], [2.0, 2.0], [1.0, 1.0], [0, 0])
    assert (a.length, a.cost, a.violating_steps, a.task_return) == (3, 2.0, 2, 1.0)
    assert a.tracking_rmse == pytest.approx(math.sqrt(3.0))
    assert (a.interventions, a.intervention_rate) == (2, pytest.approx(2 / 3))
    agg = metrics.aggregate_episodes([a, b])
    assert agg["episodes"] == 2 and agg["steps"] == 5
    assert agg["cost_total"] == 2.0 and agg["cost_mean"] == 1.0
    assert agg["cost_rate"] == pytest.approx(2.0 * 1000 / 5)
    assert agg["violating_steps_total"] == 2 and agg["violating_steps_mean"] == 1.0
    assert agg["failure_rate"] == 0.5
    assert agg["return_mean"] == pytest.approx(2.5)
    assert agg["tracking_rmse_mean"] == pytest.approx((math.sqrt(3.0) + 1.0) / 2)
    # pooled over steps (2 of 5), not the mean of per-episode rates (1/3)
    assert agg["intervention_rate"] == pytest.approx(0.4)


@given(costs_st)
def test_cost_properties(costs: list[float]) -> None:
    # oracle: plain Python loops
    assert metrics.episode_cost(costs) == pytest.approx(sum(costs))
    assert metrics.violating_steps(costs) == sum(1 for c in costs if c > 0)
    assert metrics.violating_steps(costs) <= len(costs)
    assert (metrics.episode_cost(costs) > 0) == (metrics.violating_steps(costs) > 0)


@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=40))
def test_rmse_properties(errors: list[float]) -> None:
    rmse = metrics.tracking_rmse(errors)
    assert rmse == pytest.approx(math.sqrt(sum(e * e for e in errors) / len(errors)))
    assert max(abs(e) for e in errors) + 1e-9 >= rmse >= 0.0
    assert metrics.tracking_rmse([2.0 * e for e in errors]) == pytest.approx(2.0 * rmse)


@given(st.lists(costs_st, min_size=1, max_size=10))
def test_failure_rate_matches_episode_counts(episodes: list[list[float]]) -> None:
    counts = [metrics.violating_steps(ep) for ep in episodes]
    expected = sum(1 for ep in episodes if any(c > 0 for c in ep)) / len(episodes)
    assert metrics.failure_rate(counts) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (lambda: metrics.episode_cost([0.0, -1.0]), "costs must be >= 0"),
        (lambda: metrics.violating_steps([np.nan]), "costs must be finite"),
        (lambda: metrics.failure_rate([]), "at least one episode"),
        (lambda: metrics.cost_rate(1.0, 0), "steps=0"),
        (lambda: metrics.tracking_rmse([]), "at least one step"),
        (lambda: metrics.step_cost({"cost": -0.5}), "info['cost']"),
        (lambda: metrics.mean_std([]), "at least one value"),
        (lambda: metrics.episode_metrics([0.0], [0.0, 1.0], [0.0], [False]), "rewards=2"),
        (lambda: metrics.aggregate_episodes([]), "at least one episode"),
    ],
)
def test_bad_input_raises_clear_error(call, fragment: str) -> None:
    with pytest.raises(AgentInputError, match=fragment.replace("[", r"\[").replace("(", r"\(")):
        call()
