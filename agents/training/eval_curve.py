"""Held-out evaluation during training: the curve a reviewer reads (return and cost of the
deterministic policy against training steps), and λ over time.

Every ``config.curve.every`` training env steps (default 50 000,
:class:`~agents.training.curve_settings.CurveSettings`) :class:`EvalCurveCallback` runs the
current policy deterministically on a fixed set of episodes of their own (env seeds
``config.curve.seeds``, 30000..30015 by default, disjoint from the tuning and the reported
evaluation episodes: :class:`agents.comparison.protocol.Protocol` checks it), as the arm is
deployed (the shielded arm behind ``VectorBarrierShield`` with its own settings), all episodes
as one batch of the native vector env (:func:`agents.training.evaluation.run_episodes`, the
one evaluation path), so a point costs about one
episode's worth of batched steps. Points are taken at the start of a rollout, right after
PPO's update (the moment of the resumable checkpoint, :mod:`agents.training.resume`): at step
0, at the first rollout past each multiple of ``every``, and at the end of training.

λ is read at every rollout start, whatever the arm keeps it in (:func:`current_lambda`): the
cost-critic learners' ``multiplier`` (:mod:`agents.training.ppo_lagrangian`), or the price of
the cost penalty wrapper (the fixed λ of ``penalty``, the one the Lagrangian callback moves).

Evaluating neither draws from the global generators nor touches the training envs, so a run
trains bit-identically with or without its curve; the callback's points and schedule go into
the resumable checkpoint, so a resumed run's curve has every point once.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from agents.errors import AgentInputError
from agents.training import metrics
from agents.training.callbacks import KeptState
from agents.training.config import RunConfig
from agents.training.evaluation import run_episodes


def current_lambda(model: Any) -> float | None:
    """The run's Lagrange multiplier or cost price now, None for an arm without one.

    :param model: the SB3 model being trained.
    :return: ``model.multiplier.value`` (the cost-critic learners), else the ``penalty_lambda``
        of the :class:`~agents.training.vec_wrappers.VecCostPenalty` in its env, else None.
    """
    from agents.training.vec_wrappers import VecCostPenalty, find_wrapper

    multiplier = getattr(model, "multiplier", None)
    if multiplier is not None:
        return float(multiplier.value)
    penalty = find_wrapper(model.get_env(), VecCostPenalty)
    return None if penalty is None else float(penalty.penalty_lambda)


def curve_point(episodes: Sequence[metrics.EpisodeMetrics]) -> dict[str, Any]:
    """One point of the curve: the means over its episodes.

    :param episodes: the point's episodes.
    :return: ``return_mean``, ``cost_mean`` (constraint violations per episode),
        ``violating_steps_mean``, ``failure_rate``, ``intervention_rate``.
    """
    agg = metrics.aggregate_episodes(episodes)
    return {
        "return_mean": agg["return_mean"],
        "cost_mean": agg["cost_mean"],
        "violating_steps_mean": agg["violating_steps_mean"],
        "failure_rate": agg["failure_rate"],
        "intervention_rate": agg["intervention_rate"],
    }


class EvalCurveCallback(KeptState, BaseCallback):
    """The held-out evaluation curve and λ over time of one run (see the module docstring).

    :param config: the run (its ``curve``, with ``every`` > 0, its env and, for the shielded
        arm, its shield).
    :param make_venv: builds the evaluation vector env of ``config.curve.episodes`` sub-envs
        (None: :func:`agents.training.envs.make_vec_env`, shielded for the shielded arm).
    :raises AgentInputError: for a config without a curve (``every`` 0).
    """

    #: The attributes a resumable checkpoint keeps: the points, the λ samples, the next due step.
    STATE_KEYS = ("points", "lambdas", "_next")

    def __init__(self, config: RunConfig, make_venv: Callable[[], Any] | None = None) -> None:
        super().__init__(0)
        if config.curve.every <= 0:
            raise AgentInputError(f"{config.name}: the curve's every must be > 0, got 0")
        self.config = config
        self.make_venv = make_venv
        self.seeds = list(config.curve.seeds)
        self.points: list[dict[str, Any]] = []
        self.lambdas: list[dict[str, Any]] = []
        self._next = 0
        self._venv: Any = None
        self.wall_s = 0.0

    def _on_training_start(self) -> None:
        if self._venv is None:
            if self.make_venv is not None:
                self._venv = self.make_venv()
            else:
                from agents.training.envs import make_vec_env

                shielded = self.config.arm == "shielded"
                self._venv = make_vec_env(self.config, len(self.seeds), shielded=shielded)

    def _evaluate(self) -> None:
        start = time.perf_counter()
        steps = int(self.num_timesteps)
        point = {
            "timesteps": steps,
            **curve_point(run_episodes(self.model, self._venv, self.seeds)),
        }
        lam = current_lambda(self.model)
        if lam is not None:
            point["lambda"] = lam
        self.points.append(point)
        every = self.config.curve.every
        self._next = (steps // every + 1) * every
        self.wall_s += time.perf_counter() - start

    def _sample_lambda(self) -> None:
        lam = current_lambda(self.model)
        steps = int(self.num_timesteps)
        if lam is not None and not (self.lambdas and self.lambdas[-1]["timesteps"] == steps):
            self.lambdas.append({"timesteps": steps, "lambda": lam})

    def _on_rollout_start(self) -> None:
        self._sample_lambda()
        if self.num_timesteps >= self._next:
            self._evaluate()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._sample_lambda()
        if not self.points or self.points[-1]["timesteps"] < self.num_timesteps:
            self._evaluate()
        if self._venv is not None:
            self._venv.close()
            self._venv = None

    def summary(self) -> dict[str, Any]:
        """The curve for the run's results (``train["eval_curve"]``).

        :return: ``every``, ``episode_seeds`` ([first, last]), ``deterministic``, ``shielded``,
            ``points`` (``timesteps`` and :func:`curve_point`'s figures, ``lambda`` for an arm
            with one) and ``lambda`` (``timesteps``, ``lambda`` at every rollout start; empty
            for an arm without one).
        """
        return {
            "every": self.config.curve.every,
            "episode_seeds": [self.seeds[0], self.seeds[-1]],
            "deterministic": True,
            "shielded": self.config.arm == "shielded",
            "points": list(self.points),
            "lambda": list(self.lambdas),
        }
