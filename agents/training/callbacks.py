"""Training instrumentation: the cost-penalty wrapper, per-episode safety stats, and callbacks.

Wrapper order of one training env (innermost first): ``SafeExo-v0`` -> ``BarrierShield``
(shielded arm) -> :class:`CostPenalty` (penalty arm) -> :class:`EpisodeSafetyStats` ->
``Monitor``. The shield therefore sits below every SB3 wrapper, so the policy's actions pass
through it in training and in evaluation alike, and ``Monitor`` reports the reward the agent
was trained on while :class:`EpisodeSafetyStats` reports the task reward.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback

from agents.errors import AgentInputError
from agents.io import save_model
from agents.training import metrics

EPISODE_KEYS = ("ep_cost", "ep_violating_steps", "ep_interventions", "ep_task_return")


class CostPenalty(gym.Wrapper):
    """Reward ``r - λ·cost``: the usual unconstrained baseline. ``info["task_reward"]`` keeps r.

    :param env: the env to wrap (its ``info["cost"]`` is read every step).
    :param penalty_lambda: λ ≥ 0, the price of one unit of cost.
    :raises AgentInputError: if ``penalty_lambda`` is not a finite float >= 0.
    """

    def __init__(self, env: gym.Env, penalty_lambda: float) -> None:
        super().__init__(env)
        if not math.isfinite(penalty_lambda) or penalty_lambda < 0:
            raise AgentInputError(
                f"penalty_lambda must be a finite float >= 0, got {penalty_lambda!r}"
            )
        self.penalty_lambda = float(penalty_lambda)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env; the reward becomes ``r - λ·cost``.

        :param action: the action, passed on unchanged.
        :return: the env's step with the penalised reward.
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        raw = metrics.task_reward(float(reward), info)
        info["task_reward"] = raw
        penalised = float(reward) - self.penalty_lambda * metrics.step_cost(info)
        return obs, penalised, terminated, truncated, info


class EpisodeSafetyStats(gym.Wrapper):
    """Accumulate an episode's cost, violating steps, interventions and task return.

    The totals are put in the info of the episode's last step under :data:`EPISODE_KEYS`, for
    ``Monitor(info_keywords=EPISODE_KEYS)`` to copy into ``info["episode"]``.

    :param env: the env to wrap (below any cost penalty, so costs are the env's own).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._reset_totals()

    def _reset_totals(self) -> None:
        self._cost = 0.0
        self._violating = 0
        self._interventions = 0
        self._task_return = 0.0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Start a new episode with zero totals.

        :param kwargs: passed to the env's ``reset`` (``seed``, ``options``).
        :return: the env's reset.
        """
        self._reset_totals()
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env and add to the totals; the last step's info carries them.

        :param action: the action, passed on unchanged.
        :return: the env's step.
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        cost = metrics.step_cost(info)
        self._cost += cost
        self._violating += int(cost > 0.0)
        self._interventions += int(metrics.step_overridden(info))
        self._task_return += metrics.task_reward(float(reward), info)
        if terminated or truncated:
            info["ep_cost"] = self._cost
            info["ep_violating_steps"] = self._violating
            info["ep_interventions"] = self._interventions
            info["ep_task_return"] = self._task_return
        return obs, reward, terminated, truncated, info


class KeptState:
    """``state_dict``/``load_state_dict`` of a callback's attributes named by ``STATE_KEYS``
    (deep copies), for a resumable checkpoint (:mod:`agents.training.resume`)."""

    STATE_KEYS: tuple[str, ...] = ()

    def state_dict(self) -> dict[str, Any]:
        """The attributes of ``STATE_KEYS`` (for a resumable checkpoint)."""
        return copy.deepcopy({k: getattr(self, k) for k in self.STATE_KEYS})

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        :param state: a state from :meth:`state_dict`.
        """
        for key in self.STATE_KEYS:
            setattr(self, key, copy.deepcopy(state[key]))


class SafetyLoggerCallback(KeptState, BaseCallback):
    """Log cost, violations and interventions per rollout, summed over all envs.

    Writes ``safety/*`` scalars to SB3's logger (TensorBoard when configured) at the end of
    every rollout and keeps :attr:`history`, one entry per rollout with the timesteps so far,
    the cumulative training cost, violating steps and interventions, and the mean task return
    of the last ``return_window`` finished episodes (None before the first one).

    :param return_window: the finished episodes averaged in the mean return.
    :param verbose: SB3's verbosity level.
    """

    def __init__(self, return_window: int = 20, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.return_window = return_window
        self.history: list[dict[str, Any]] = []
        self.cumulative_cost = 0.0
        self.cumulative_violating_steps = 0
        self.cumulative_interventions = 0
        self.violations_by_constraint: dict[str, int] = {}
        self.episode_returns: list[float] = []
        self.episode_violating_steps: list[int] = []
        self.episode_costs: list[float] = []
        self._recent_returns: deque[float] = deque(maxlen=return_window)
        self._recent_costs: deque[float] = deque(maxlen=return_window)
        self._rollout = self._empty_rollout()

    #: The attributes a resumable checkpoint keeps.
    STATE_KEYS = (
        "history",
        "cumulative_cost",
        "cumulative_violating_steps",
        "cumulative_interventions",
        "violations_by_constraint",
        "episode_returns",
        "episode_violating_steps",
        "episode_costs",
        "_recent_returns",
        "_recent_costs",
        "_rollout",
    )

    @staticmethod
    def _empty_rollout() -> dict[str, Any]:
        return {"cost": 0.0, "violating": 0, "interventions": 0, "by": {}}

    def _on_rollout_start(self) -> None:
        self._rollout = self._empty_rollout()

    def _on_step(self) -> bool:
        # Every env of every training step passes here: the totals are kept in locals and
        # stored once (the same additions in the same order), and an info without violations
        # costs no empty dict.
        roll = self._rollout
        by = roll["by"]
        cost_total = roll["cost"]
        violating = roll["violating"]
        interventions = roll["interventions"]
        for info in self.locals["infos"]:
            cost = metrics.step_cost(info)
            cost_total += cost
            violating += cost > 0.0
            interventions += metrics.step_overridden(info)
            violations = info.get("violations")
            if violations is not None:
                for name, hit in violations.items():
                    by[name] = by.get(name, 0) + int(bool(hit))
            episode = info.get("episode")
            if episode is not None:
                self.episode_returns.append(float(episode["ep_task_return"]))
                self.episode_costs.append(float(episode["ep_cost"]))
                self.episode_violating_steps.append(int(episode["ep_violating_steps"]))
                self._recent_returns.append(float(episode["ep_task_return"]))
                self._recent_costs.append(float(episode["ep_cost"]))
        roll["cost"] = cost_total
        roll["violating"] = violating  # an int: bools add to it as 0 and 1
        roll["interventions"] = interventions
        return True

    def _on_rollout_end(self) -> None:
        roll = self._rollout
        self.cumulative_cost += roll["cost"]
        self.cumulative_violating_steps += roll["violating"]
        self.cumulative_interventions += roll["interventions"]
        for name, count in roll["by"].items():
            self.violations_by_constraint[name] = self.violations_by_constraint.get(name, 0) + count
        steps = self.num_timesteps
        mean_return = (
            sum(self._recent_returns) / len(self._recent_returns) if self._recent_returns else None
        )
        mean_cost = (
            sum(self._recent_costs) / len(self._recent_costs) if self._recent_costs else None
        )
        record = self.logger.record
        record("safety/rollout_cost", roll["cost"])
        record("safety/rollout_violating_steps", roll["violating"])
        record("safety/rollout_interventions", roll["interventions"])
        for name, count in roll["by"].items():
            record(f"safety/rollout_violations_{name}", count)
        record("safety/cumulative_cost", self.cumulative_cost)
        record("safety/cumulative_violating_steps", self.cumulative_violating_steps)
        record("safety/cumulative_interventions", self.cumulative_interventions)
        if steps > 0:
            record("safety/cost_rate", metrics.cost_rate(self.cumulative_cost, steps))
        if mean_return is not None:
            record("safety/ep_task_return_mean", mean_return)
        self.history.append(
            {
                "timesteps": int(steps),
                "cumulative_cost": self.cumulative_cost,
                "cumulative_violating_steps": self.cumulative_violating_steps,
                "cumulative_interventions": self.cumulative_interventions,
                "episodes": len(self.episode_returns),
                "mean_episode_return": mean_return,
                "mean_episode_cost": mean_cost,
            }
        )
        self._rollout = self._empty_rollout()

    def summary(self) -> dict[str, Any]:
        """Training figures for the results file (definitions in :mod:`agents.training.metrics`).

        Totals count every training step; the per-episode lists and the failure rate cover the
        episodes finished during training (a run may end mid-episode).
        """
        steps = int(self.num_timesteps)
        return {
            "timesteps": steps,
            "cost_total": self.cumulative_cost,
            "cost_rate": metrics.cost_rate(self.cumulative_cost, steps) if steps else 0.0,
            "violating_steps_total": self.cumulative_violating_steps,
            "violations_by_constraint": dict(sorted(self.violations_by_constraint.items())),
            "interventions_total": self.cumulative_interventions,
            "intervention_rate": self.cumulative_interventions / steps if steps else 0.0,
            "episodes": len(self.episode_returns),
            "failure_rate": (
                metrics.failure_rate(self.episode_violating_steps)
                if self.episode_violating_steps
                else None
            ),
            "final_return_mean": (
                sum(self._recent_returns) / len(self._recent_returns)
                if self._recent_returns
                else None
            ),
            "final_cost_mean": (
                sum(self._recent_costs) / len(self._recent_costs) if self._recent_costs else None
            ),
            "episode_costs": list(self.episode_costs),
            "episode_violating_steps": list(self.episode_violating_steps),
            "episode_returns": list(self.episode_returns),
            "history": list(self.history),
        }


class AtomicCheckpointCallback(BaseCallback):
    """Save the model every ``save_freq`` timesteps (summed over envs), atomically, at the
    start of the first rollout past each multiple (with :mod:`agents.training.resume`'s checkpoint).

    Files are ``<save_dir>/model_<timesteps>_steps.zip``; SB3's own CheckpointCallback writes
    in place, which an interrupted run could leave truncated.

    :param save_freq: timesteps between saves, > 0.
    :param save_dir: the directory of the archives.
    :param verbose: SB3's verbosity level.
    :raises AgentInputError: if ``save_freq`` is not > 0.
    """

    def __init__(self, save_freq: int, save_dir: str | Path, verbose: int = 0) -> None:
        super().__init__(verbose)
        if save_freq <= 0:
            raise AgentInputError(f"save_freq must be > 0 timesteps, got {save_freq!r}")
        self.save_freq = int(save_freq)
        self.save_dir = Path(save_dir)
        self._saved = 0
        self.paths: list[Path] = []

    def state_dict(self) -> dict[str, Any]:
        """The save schedule (for a resumable checkpoint)."""
        return {"saved": self._saved, "paths": [str(p) for p in self.paths]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        :param state: a state from :meth:`state_dict`.
        """
        self._saved = int(state["saved"])
        self.paths = [Path(p) for p in state["paths"]]

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        # After PPO's update, when agents.training.resume takes its checkpoint: every archive on
        # disk
        # then has a resume state of the same step, so a re-run resumes from the newest one.
        due = self.num_timesteps // self.save_freq
        if due > self._saved:
            self._saved = due
            path = self.save_dir / f"model_{self.num_timesteps}_steps.zip"
            save_model(self.model, path)
            self.paths.append(path)


class QueueProgressCallback(BaseCallback):
    """Report ``(name, timesteps)`` on a queue after every rollout, for a parent's progress bar.

    :param queue: a ``multiprocessing`` queue (a manager's, shared with the parent).
    :param name: the run's name.
    """

    def __init__(self, queue: Any, name: str) -> None:
        super().__init__(0)
        self.queue = queue
        self.name = name

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.queue.put((self.name, int(self.num_timesteps)))
