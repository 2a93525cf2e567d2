"""Safety and performance metrics, one small pure function each.

The same functions serve training (the callback, summed over all envs) and evaluation (per
episode), so a "violating step" or an "intervention" means the same thing in every table:

- a step's **cost** is ``info["cost"]``, the number of constraints violated in that step
  (between samples included; > 0 iff any is), so an episode's cost counts constraint
  violations per step, summed, and can exceed its violating steps; a step is **violating**
  iff its cost is > 0;
- a step is an **intervention** iff the shield overrode the proposed action
  (``info["shield"]["overridden"]``); an unshielded env has none;
- the **task reward** is the env's own reward, before any cost penalty or shield penalty.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from agents.errors import AgentInputError

COST_RATE_STEPS = 1000  # cost rates are per this many env steps


def _as_1d(values: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1:
        raise AgentInputError(f"{name} must be a 1-D sequence, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AgentInputError(f"{name} must be finite, got {arr[~np.isfinite(arr)][:3]!r}")
    return arr


def _costs(costs: Sequence[float] | np.ndarray) -> np.ndarray:
    arr = _as_1d(costs, "costs")
    if np.any(arr < 0):
        raise AgentInputError(f"costs must be >= 0, got {arr[arr < 0][:3]!r}")
    return arr


def step_cost(info: Mapping[str, Any]) -> float:
    """The cost of one step: ``info["cost"]`` (0 when the env reports none).

    :param info: the step's info dict.
    :return: the cost, a finite float >= 0.
    :raises AgentInputError: for a negative or non-finite cost.
    """
    cost = float(info.get("cost", 0.0))
    if not math.isfinite(cost) or cost < 0.0:
        raise AgentInputError(f"info['cost'] must be a finite float >= 0, got {cost!r}")
    return cost


def step_overridden(info: Mapping[str, Any]) -> bool:
    """Whether the shield overrode the proposed action in this step (False when unshielded).

    :param info: the step's info dict.
    :return: ``info["shield"]["overridden"]``, False without a shield.
    """
    shield = info.get("shield")
    return bool(shield.get("overridden", False)) if shield else False


def task_reward(reward: float, info: Mapping[str, Any]) -> float:
    """The env's own reward, undoing a cost penalty or a shield's intervention penalty.

    :param reward: the reward the step returned.
    :param info: the step's info dict (``task_reward`` or ``shield.raw_reward`` if present).
    :return: the task reward.
    """
    return float(_reported_task_reward(reward, info))


def task_rewards(rewards: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
    """:func:`task_reward` of a Gymnasium vector env's step: its reward array and its info of
    arrays (``info["shield"]["raw_reward"]`` when a vector shield penalised the reward).

    :param rewards: the step's rewards, one per sub-env.
    :param info: the step's info dict of arrays.
    :return: the task rewards, float, one per sub-env.
    """
    return np.asarray(_reported_task_reward(rewards, info), dtype=float)


def _reported_task_reward(reward: Any, info: Mapping[str, Any]) -> Any:
    """The one rule of both: a cost penalty's ``task_reward``, else a shield's ``raw_reward``,
    else the reward itself."""
    if "task_reward" in info:
        return info["task_reward"]
    shield = info.get("shield")
    if shield and "raw_reward" in shield:
        return shield["raw_reward"]
    return reward


def episode_cost(costs: Sequence[float] | np.ndarray) -> float:
    """Sum of the per-step costs of one episode.

    :param costs: the per-step costs, finite and >= 0.
    :return: their sum.
    """
    return float(np.sum(_costs(costs)))


def violating_steps(costs: Sequence[float] | np.ndarray) -> int:
    """Number of steps whose cost is > 0.

    :param costs: the per-step costs, finite and >= 0.
    :return: the number of violating steps.
    """
    return int(np.count_nonzero(_costs(costs) > 0.0))


def failure_rate(episode_violating_steps: Sequence[float] | np.ndarray) -> float:
    """Fraction of episodes with at least one violating step.

    :param episode_violating_steps: the violating steps of each episode (at least one).
    :return: the fraction in [0, 1].
    :raises AgentInputError: for no episodes.
    """
    arr = _as_1d(episode_violating_steps, "episode_violating_steps")
    if arr.size == 0:
        raise AgentInputError("failure_rate needs at least one episode, got none")
    return float(np.count_nonzero(arr > 0) / arr.size)


def cost_rate(total_cost: float, steps: int) -> float:
    """Cost per :data:`COST_RATE_STEPS` (1000) env steps.

    :param total_cost: the summed cost, finite and >= 0.
    :param steps: the env steps it was summed over, > 0.
    :return: the cost rate.
    :raises AgentInputError: if ``steps <= 0`` or ``total_cost`` is not finite and >= 0.
    """
    if steps <= 0:
        raise AgentInputError(f"cost_rate needs steps > 0, got steps={steps!r}")
    if not math.isfinite(total_cost) or total_cost < 0:
        raise AgentInputError(f"cost_rate needs a finite total_cost >= 0, got {total_cost!r}")
    return float(total_cost) * COST_RATE_STEPS / steps


def episode_return(rewards: Sequence[float] | np.ndarray) -> float:
    """Undiscounted sum of the rewards of one episode.

    :param rewards: the per-step rewards, finite.
    :return: their sum.
    """
    return float(np.sum(_as_1d(rewards, "rewards")))


def tracking_rmse(tracking_errors: Sequence[float] | np.ndarray) -> float:
    """Root mean square of the tracking errors ``y - ref``: ``sqrt(mean(e**2))``.

    :param tracking_errors: the per-step errors, finite (at least one).
    :return: the RMSE.
    :raises AgentInputError: for no steps.
    """
    arr = _as_1d(tracking_errors, "tracking_errors")
    if arr.size == 0:
        raise AgentInputError("tracking_rmse needs at least one step, got none")
    return float(np.sqrt(np.mean(arr**2)))


def intervention_rate(overridden: Sequence[bool] | np.ndarray) -> float:
    """Fraction of steps in which the shield overrode the action (0 for no steps).

    :param overridden: the per-step override flags.
    :return: the fraction in [0, 1].
    :raises AgentInputError: if ``overridden`` is not 1-D.
    """
    arr = np.asarray(overridden, dtype=bool)
    if arr.ndim != 1:
        raise AgentInputError(f"overridden must be a 1-D sequence, got shape {arr.shape}")
    return float(np.count_nonzero(arr) / arr.size) if arr.size else 0.0


def mean_std(values: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1; 0 for a single value) across runs.

    :param values: the values, finite (at least one).
    :return: ``(mean, std)``.
    :raises AgentInputError: for no values.
    """
    arr = _as_1d(values, "values")
    if arr.size == 0:
        raise AgentInputError("mean_std needs at least one value, got none")
    std = float(np.std(arr, ddof=1)) if arr.size > 1 else 0.0
    return float(np.mean(arr)), std


@dataclass(frozen=True)
class EpisodeMetrics:
    """The figures of one evaluation episode.

    :param length: its steps.
    :param cost: its summed cost.
    :param violating_steps: its steps with cost > 0.
    :param task_return: its undiscounted task return.
    :param tracking_rmse: the RMSE of its tracking errors.
    :param interventions: its steps in which the shield overrode the action.
    :param intervention_rate: ``interventions / length``.
    """

    length: int
    cost: float
    violating_steps: int
    task_return: float
    tracking_rmse: float
    interventions: int
    intervention_rate: float


def episode_metrics(
    costs: Sequence[float] | np.ndarray,
    rewards: Sequence[float] | np.ndarray,
    tracking_errors: Sequence[float] | np.ndarray,
    overridden: Sequence[bool] | np.ndarray,
) -> EpisodeMetrics:
    """Summarise one episode from its per-step sequences (all of one length).

    :param costs: the per-step costs.
    :param rewards: the per-step task rewards.
    :param tracking_errors: the per-step tracking errors.
    :param overridden: the per-step override flags.
    :return: the episode's figures.
    :raises AgentInputError: if the per-step sequences differ in length.
    """
    lengths = {len(costs), len(rewards), len(tracking_errors), len(overridden)}
    if len(lengths) != 1:
        raise AgentInputError(
            f"episode_metrics needs per-step sequences of one length, got costs={len(costs)}, "
            f"rewards={len(rewards)}, tracking_errors={len(tracking_errors)}, "
            f"overridden={len(overridden)}"
        )
    flags = np.asarray(overridden, dtype=bool)
    return EpisodeMetrics(
        length=len(costs),
        cost=episode_cost(costs),
        violating_steps=violating_steps(costs),
        task_return=episode_return(rewards),
        tracking_rmse=tracking_rmse(tracking_errors),
        interventions=int(np.count_nonzero(flags)),
        intervention_rate=intervention_rate(flags),
    )


def aggregate_episodes(episodes: Sequence[EpisodeMetrics]) -> dict[str, Any]:
    """Evaluation figures over several episodes (means per episode, totals, failure rate).

    The intervention rate pools all steps (interventions / steps), so long and short episodes
    weigh by their length, as in training.

    :param episodes: the episodes' figures (at least one).
    :return: ``episodes``, ``steps``, totals, means, ``failure_rate``, ``intervention_rate``
        and ``per_episode``.
    :raises AgentInputError: for no episodes.
    """
    if not episodes:
        raise AgentInputError("aggregate_episodes needs at least one episode, got none")
    steps = sum(e.length for e in episodes)
    interventions = sum(e.interventions for e in episodes)
    cost_total = float(sum(e.cost for e in episodes))
    return {
        "episodes": len(episodes),
        "steps": steps,
        "cost_total": cost_total,
        "cost_mean": cost_total / len(episodes),
        "cost_rate": cost_rate(cost_total, steps),
        "violating_steps_total": int(sum(e.violating_steps for e in episodes)),
        "violating_steps_mean": float(np.mean([e.violating_steps for e in episodes])),
        "failure_rate": failure_rate([e.violating_steps for e in episodes]),
        "return_mean": float(np.mean([e.task_return for e in episodes])),
        "tracking_rmse_mean": float(np.mean([e.tracking_rmse for e in episodes])),
        "interventions_total": int(interventions),
        "intervention_rate": interventions / steps if steps else 0.0,
        "per_episode": [asdict(e) for e in episodes],
    }
