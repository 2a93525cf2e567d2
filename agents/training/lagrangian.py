"""A PID-adapted cost penalty on stable-baselines3: the multiplier λ, its update rules and its
callback.

The ``penalty_pid`` arm (called ``lagrangian`` before issue 19; it is an RCPO-style penalty with
one critic, not the field's PPO-Lagrangian, which is :mod:`agents.training.ppo_lagrangian`)
trains PPO on the reward ``r - λ·c`` (:class:`agents.training.vec_wrappers.
VecCostPenalty`, the same wrapper as the fixed-λ ``penalty`` arm) and moves λ after every rollout
from the measured cost per episode ``J_c`` against the cost limit ``d``:

- ``update: pid`` — the PID Lagrangian of Stooke, Achiam & Abbeel (2020), "Responsive Safety in
  Reinforcement Learning by PID Lagrangian Methods", Alg. 2 (gains ``kp``, ``ki``, ``kd``,
  exponential moving averages on the proportional and derivative inputs, a derivative over
  ``d_delay`` updates):
  ``Δ = J_c − d``; ``I ← max(0, I + ki·Δ)``; ``P ← EMA(Δ)``; ``D ← max(0, EMA(J_c) − EMA(J_c)
  d_delay updates ago)``; ``λ = min(λ_max, max(0, kp·P + I + kd·D))``.
- ``update: gradient`` — projected gradient ascent on the dual: ``λ ← min(λ_max, max(0, λ +
  lr·(J_c − d)))``.

``J_c`` is the rollout's cost per env-step times the episode length (the cost of one episode at
the rollout's rate), so λ moves after every rollout although an episode (1000 steps) spans
several. ``d = 0`` is valid: no quantity divides by ``d`` (OmniSafe issue #384 reports a NaN
there), and λ then grows while any cost remains. The settings come from the ``penalty_pid``
entry of the hyperparameter YAML, the packaged one's (OmniSafe's ``PIDLag`` defaults) being the
only home of their values (:func:`agents.training.config.lagrangian_settings`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from agents.errors import AgentInputError, check_exact_keys
from agents.training.callbacks import KeptState
from shields.field_kinds import check_field_kinds

__all__ = ["LagrangianCallback", "LagrangianSettings", "Multiplier"]


@dataclass(frozen=True)
class LagrangianSettings:
    """The multiplier's update rule and bounds (the YAML's ``penalty_pid`` entry; no defaults
    here: :func:`agents.training.config.lagrangian_settings` fills them from the packaged YAML).

    :param update: ``"pid"`` or ``"gradient"``.
    :param lambda_init: λ before the first update, >= 0.
    :param lambda_max: upper bound of λ, > 0.
    :param kp: proportional gain (pid).
    :param ki: integral gain (pid).
    :param kd: derivative gain (pid).
    :param ema_alpha_p: EMA factor of the proportional input (pid), in [0, 1).
    :param ema_alpha_d: EMA factor of the derivative input (pid), in [0, 1).
    :param d_delay: updates between the two costs of the derivative (pid), >= 1.
    :param lr: step size of gradient ascent (gradient), > 0.
    """

    update: str
    lambda_init: float
    lambda_max: float
    kp: float
    ki: float
    kd: float
    ema_alpha_p: float
    ema_alpha_d: float
    d_delay: int
    lr: float

    def __post_init__(self) -> None:
        """Refuse a rule or a value out of range.

        :raises AgentInputError: naming the setting and its value.
        """
        check_field_kinds(self, AgentInputError)
        if self.update not in ("pid", "gradient"):
            raise AgentInputError(
                f"lagrangian.update must be 'pid' or 'gradient', got {self.update!r}"
            )
        checks = {
            "lambda_init": self.lambda_init >= 0,
            "lambda_max": self.lambda_max > 0,
            "kp": self.kp >= 0,
            "ki": self.ki >= 0,
            "kd": self.kd >= 0,
            "ema_alpha_p": 0 <= self.ema_alpha_p < 1,
            "ema_alpha_d": 0 <= self.ema_alpha_d < 1,
            "lr": self.lr > 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise AgentInputError(f"lagrangian.{name} is out of range: {value!r}")
        if not (isinstance(self.d_delay, int) and self.d_delay >= 1):
            raise AgentInputError(f"lagrangian.d_delay must be an int >= 1, got {self.d_delay!r}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> LagrangianSettings:
        """Settings from a complete YAML entry.

        :param data: the ``penalty_pid`` mapping, every setting given.
        :return: the settings.
        :raises AgentInputError: for an unknown or a missing key, or a value out of range.
        """
        check_exact_keys("lagrangian", data, cls.__dataclass_fields__)
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """The settings as JSON data."""
        return asdict(self)


class Multiplier:
    """λ and the state of its update rule.

    :param settings: the update rule and bounds.
    :param cost_limit: ``d`` >= 0, in cost per episode.
    :raises AgentInputError: if ``cost_limit`` is not a finite float >= 0.
    """

    def __init__(self, settings: LagrangianSettings, cost_limit: float) -> None:
        if not (math.isfinite(cost_limit) and cost_limit >= 0):
            raise AgentInputError(f"cost_limit must be a finite float >= 0, got {cost_limit!r}")
        self.settings = settings
        self.cost_limit = float(cost_limit)
        self.value = float(settings.lambda_init)
        self._integral = float(settings.lambda_init)
        self._delta_p = 0.0
        self._cost_d = 0.0
        self._cost_ds: deque[float] = deque([0.0], maxlen=settings.d_delay)

    def update(self, episode_cost: float) -> float:
        """Move λ from one measurement of the cost per episode.

        :param episode_cost: ``J_c``, finite and >= 0.
        :return: the new λ, in ``[0, lambda_max]``.
        :raises AgentInputError: if ``episode_cost`` is not finite and >= 0.
        """
        if not (math.isfinite(episode_cost) and episode_cost >= 0):
            raise AgentInputError(f"episode_cost must be finite and >= 0, got {episode_cost!r}")
        s = self.settings
        delta = float(episode_cost) - self.cost_limit
        if s.update == "gradient":
            raw = self.value + s.lr * delta
        else:
            self._integral = max(0.0, self._integral + s.ki * delta)
            self._delta_p = s.ema_alpha_p * self._delta_p + (1 - s.ema_alpha_p) * delta
            self._cost_d = s.ema_alpha_d * self._cost_d + (1 - s.ema_alpha_d) * episode_cost
            derivative = max(0.0, self._cost_d - self._cost_ds[0])
            self._cost_ds.append(self._cost_d)
            raw = s.kp * self._delta_p + self._integral + s.kd * derivative
        self.value = min(s.lambda_max, max(0.0, raw))
        return self.value

    def state_dict(self) -> dict[str, Any]:
        """The state to checkpoint (λ and the PID memory)."""
        return {
            "value": self.value,
            "integral": self._integral,
            "delta_p": self._delta_p,
            "cost_d": self._cost_d,
            "cost_ds": list(self._cost_ds),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        :param state: a state from :meth:`state_dict`.
        """
        self.value = float(state["value"])
        self._integral = float(state["integral"])
        self._delta_p = float(state["delta_p"])
        self._cost_d = float(state["cost_d"])
        self._cost_ds = deque(state["cost_ds"], maxlen=self.settings.d_delay)


class LagrangianCallback(KeptState, BaseCallback):
    """After every rollout, update λ from the rollout's cost per episode and hand it to the
    penalty wrapper; log ``lagrangian/*`` and keep :attr:`history`.

    :param multiplier: λ and its rule.
    :param penalty: the wrapper whose ``penalty_lambda`` the next rollout uses.
    :param episode_steps: the episode length ``T`` that turns a cost per step into ``J_c``.
    """

    STATE_KEYS = ("history", "_cost", "_steps")

    def __init__(self, multiplier: Multiplier, penalty: Any, episode_steps: int) -> None:
        super().__init__(0)
        self.multiplier = multiplier
        self.penalty = penalty
        self.episode_steps = int(episode_steps)
        self.history: list[dict[str, float]] = []
        self._cost = 0.0
        self._steps = 0
        penalty.penalty_lambda = multiplier.value

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            self._cost += float(info.get("cost", 0.0))
        self._steps += len(self.locals["infos"])
        return True

    def _on_rollout_end(self) -> None:
        if self._steps == 0:
            return
        episode_cost = self._cost / self._steps * self.episode_steps
        lam = self.multiplier.update(episode_cost)
        self.penalty.penalty_lambda = lam
        self.logger.record("lagrangian/lambda", lam)
        self.logger.record("lagrangian/episode_cost", episode_cost)
        self.history.append(
            {"timesteps": int(self.num_timesteps), "lambda": lam, "episode_cost": episode_cost}
        )
        self._cost, self._steps = 0.0, 0

    def state_dict(self) -> dict[str, Any]:
        """The callback's and the multiplier's state (for a resumable checkpoint)."""
        return {**super().state_dict(), "multiplier": self.multiplier.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        :param state: a state from :meth:`state_dict`.
        """
        super().load_state_dict(state)
        self.multiplier.load_state_dict(state["multiplier"])
        self.penalty.penalty_lambda = self.multiplier.value


def penalty_callback(config: Any, venv: Any) -> LagrangianCallback:
    """The ``penalty_pid`` arm's callback: its multiplier from the run's settings, moving the
    price of the :class:`~agents.training.vec_wrappers.VecCostPenalty` in ``venv``.

    :param config: the run's :class:`~agents.training.config.RunConfig`.
    :param venv: the training env stack, holding a ``VecCostPenalty``.
    :return: the callback.
    """
    from agents.training.vec_wrappers import VecCostPenalty, find_wrapper

    settings = LagrangianSettings.from_mapping(config.lagrangian)
    multiplier = Multiplier(settings, float(config.cost_limit or 0.0))
    episode_steps = config.max_episode_steps or 1000
    return LagrangianCallback(multiplier, find_wrapper(venv, VecCostPenalty), episode_steps)
