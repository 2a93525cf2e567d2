"""The Lagrange multipliers of the ``ppo_lag`` and ``cppo_pid`` arms, as OmniSafe defines them.

Both move λ once per epoch from ``J_c``, the mean cost of the episodes that finished in that
epoch, against the cost limit ``d`` (cost per episode):

- :class:`GradientLagrange` — OmniSafe's ``Lagrange`` (the multiplier of PPOLag): λ is a
  parameter minimising the loss ``−λ·(J_c − d)`` with a torch optimizer (``lambda_optimizer``,
  OmniSafe's default ``"Adam"``, lr 0.035), then clamped to ``[0, lagrangian_upper_bound]``
  (``clamp_(0, upper)``, no upper bound by default). With ``"SGD"`` this is the projected
  gradient ascent ``λ ← max(0, λ + lr·(J_c − d))``; with ``"Adam"`` the step is Adam's
  (β = (0.9, 0.999), ε = 1e-8, torch's defaults) on the gradient ``−(J_c − d)``, so λ moves by
  about ``lr`` per epoch whatever the size of the violation.
- :class:`PIDLagrange` — OmniSafe's ``PIDLagrangian`` (the multiplier of CPPOPID). Its update
  is :class:`agents.training.lagrangian.Multiplier`'s ``pid`` rule (the same arithmetic as
  OmniSafe's
  ``pid_update``), reused here. ``sum_norm`` (OmniSafe's default) leaves λ unbounded above in
  OmniSafe: here the bound is then the largest float; ``diff_norm`` is refused (not
  implemented).

``d = 0`` is valid: nothing divides by ``d`` or by ``J_c``, and ``J_c = d`` leaves Adam's
first moment at 0 (no 0/0: ε is in the denominator).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, Protocol

from agents.errors import AgentInputError, check_exact_keys
from agents.training.lagrangian import LagrangianSettings, Multiplier
from shields.field_kinds import check_field_kinds

__all__ = [
    "GradientLagrange",
    "GradientLagrangeSettings",
    "LambdaRule",
    "PIDLagrange",
    "PIDLagrangeSettings",
    "make_multiplier",
    "settings_class",
]

#: Adam's constants (torch.optim.Adam's defaults, which OmniSafe uses).
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


class LambdaRule(Protocol):
    """What the learner needs of a multiplier."""

    value: float
    cost_limit: float

    def update(self, episode_cost: float) -> float:
        """Move λ from the epoch's mean episode cost.

        :param episode_cost: ``J_c``, finite and >= 0.
        :return: the new λ.
        """
        ...

    def state_dict(self) -> dict[str, Any]:
        """The state to checkpoint."""
        ...


class _YamlEntry:
    """``from_mapping`` and ``to_dict`` of a settings dataclass read from one YAML entry."""

    ENTRY: ClassVar[str]

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> Any:
        """Settings from a YAML entry over the packaged YAML's (OmniSafe's defaults or the
        protocol's tuning of them, written there and nowhere else); unknown or missing keys
        are refused.

        :param data: the entry's mapping (None: the packaged entry alone).
        :return: the settings.
        :raises AgentInputError: for an unknown or missing key or a value out of range.
        """
        from agents.training.hyperparams import packaged_entry

        data = {**packaged_entry(cls.ENTRY), **dict(data or {})}
        check_exact_keys(cls.ENTRY, data, (f.name for f in fields(cls)))  # type: ignore[arg-type]
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """The settings as JSON data."""
        return asdict(self)  # type: ignore[call-overload]


def _check_cost(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise AgentInputError(f"{name} must be a finite float >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class GradientLagrangeSettings(_YamlEntry):
    """OmniSafe's ``lagrange_cfgs`` of PPOLag (the YAML's ``ppo_lag`` entry; no defaults here:
    :meth:`from_mapping` fills them from the packaged YAML).

    :param lagrangian_multiplier_init: λ before the first update (floored at 0, as recent
        OmniSafe does; older versions floor it at 1e-5).
    :param lambda_lr: the optimizer's learning rate, > 0.
    :param lambda_optimizer: ``"Adam"`` or ``"SGD"``.
    :param lagrangian_upper_bound: upper bound of λ (None: none), > 0.
    """

    ENTRY: ClassVar[str] = "ppo_lag"

    lagrangian_multiplier_init: float
    lambda_lr: float
    lambda_optimizer: str
    lagrangian_upper_bound: float | None

    def __post_init__(self) -> None:
        check_field_kinds(self, AgentInputError)
        if self.lambda_optimizer not in ("Adam", "SGD"):
            raise AgentInputError(
                f"ppo_lag.lambda_optimizer must be 'Adam' or 'SGD', got {self.lambda_optimizer!r}"
            )
        if not math.isfinite(self.lagrangian_multiplier_init):
            raise AgentInputError(
                "ppo_lag.lagrangian_multiplier_init must be finite, got "
                f"{self.lagrangian_multiplier_init!r}"
            )
        if not (math.isfinite(self.lambda_lr) and self.lambda_lr > 0):
            raise AgentInputError(f"ppo_lag.lambda_lr must be > 0, got {self.lambda_lr!r}")
        upper = self.lagrangian_upper_bound
        if upper is not None and not (math.isfinite(upper) and upper > 0):
            raise AgentInputError(
                f"ppo_lag.lagrangian_upper_bound must be None or > 0, got {upper!r}"
            )


@dataclass(frozen=True)
class PIDLagrangeSettings(_YamlEntry):
    """OmniSafe's ``lagrange_cfgs`` of CPPOPID (the YAML's ``cppo_pid`` entry), its names (no
    defaults here: :meth:`from_mapping` fills them from the packaged YAML).

    :param pid_kp: proportional gain, >= 0.
    :param pid_ki: integral gain, >= 0.
    :param pid_kd: derivative gain, >= 0.
    :param pid_d_delay: epochs between the two costs of the derivative, >= 1.
    :param pid_delta_p_ema_alpha: EMA factor of the proportional input, in [0, 1).
    :param pid_delta_d_ema_alpha: EMA factor of the derivative input, in [0, 1).
    :param sum_norm: the advantage is divided by ``1 + λ`` and λ is not bounded (OmniSafe).
    :param diff_norm: OmniSafe's ``(1 − λ)`` form; refused here.
    :param penalty_max: bound of λ when ``sum_norm`` is off, > 0.
    :param lagrangian_multiplier_init: initial integral term, >= 0.
    """

    ENTRY: ClassVar[str] = "cppo_pid"

    pid_kp: float
    pid_ki: float
    pid_kd: float
    pid_d_delay: int
    pid_delta_p_ema_alpha: float
    pid_delta_d_ema_alpha: float
    sum_norm: bool
    diff_norm: bool
    penalty_max: float
    lagrangian_multiplier_init: float

    def __post_init__(self) -> None:
        check_field_kinds(self, AgentInputError)
        if self.diff_norm:
            raise AgentInputError(
                "cppo_pid.diff_norm=True is not implemented (OmniSafe's default is False); "
                "got diff_norm=True"
            )
        if not isinstance(self.sum_norm, bool):
            raise AgentInputError(f"cppo_pid.sum_norm must be a bool, got {self.sum_norm!r}")
        try:
            self.multiplier_settings()  # the shared rule checks the ranges
        except AgentInputError as err:
            message = str(err)
            for ours, theirs in _PID_NAMES.items():
                message = message.replace(f"lagrangian.{theirs} ", f"cppo_pid.{ours} ")
            raise AgentInputError(message) from err

    def multiplier_settings(self) -> LagrangianSettings:
        """The same rule in :class:`agents.training.lagrangian.LagrangianSettings`' terms.

        :return: the ``pid`` settings (``lambda_max`` the largest float under ``sum_norm``).
        :raises AgentInputError: for a gain or factor out of range.
        """
        from agents.training.hyperparams import lagrangian_settings  # the YAML fills the rest

        return lagrangian_settings(
            {
                "update": "pid",
                "lambda_init": float(self.lagrangian_multiplier_init),
                "lambda_max": sys.float_info.max if self.sum_norm else float(self.penalty_max),
                "kp": float(self.pid_kp),
                "ki": float(self.pid_ki),
                "kd": float(self.pid_kd),
                "ema_alpha_p": float(self.pid_delta_p_ema_alpha),
                "ema_alpha_d": float(self.pid_delta_d_ema_alpha),
                "d_delay": self.pid_d_delay,
            }
        )


#: OmniSafe's PID names -> :class:`agents.training.lagrangian.LagrangianSettings`' names.
_PID_NAMES = {
    "pid_kp": "kp",
    "pid_ki": "ki",
    "pid_kd": "kd",
    "pid_d_delay": "d_delay",
    "pid_delta_p_ema_alpha": "ema_alpha_p",
    "pid_delta_d_ema_alpha": "ema_alpha_d",
    "penalty_max": "lambda_max",
    "lagrangian_multiplier_init": "lambda_init",
}


class GradientLagrange:
    """OmniSafe's ``Lagrange``: λ descends the loss ``−λ·(J_c − d)``, then ``clamp(0, upper)``.

    :param settings: optimizer, learning rate, initial value and bound.
    :param cost_limit: ``d`` >= 0, in cost per episode.
    """

    def __init__(self, settings: GradientLagrangeSettings, cost_limit: float) -> None:
        self.settings = settings
        self.cost_limit = _check_cost("cost_limit", cost_limit)
        self.value = max(float(settings.lagrangian_multiplier_init), 0.0)
        self._m = 0.0
        self._v = 0.0
        self._t = 0

    def update(self, episode_cost: float) -> float:
        """One optimizer step from the epoch's mean episode cost.

        :param episode_cost: ``J_c``, finite and >= 0.
        :return: the new λ (>= 0, <= the upper bound).
        :raises AgentInputError: for a negative or non-finite cost.
        """
        grad = -(_check_cost("episode_cost", episode_cost) - self.cost_limit)
        s = self.settings
        if s.lambda_optimizer == "SGD":
            raw = self.value - s.lambda_lr * grad
        else:
            b1, b2 = ADAM_BETAS
            self._t += 1
            self._m = b1 * self._m + (1 - b1) * grad
            self._v = b2 * self._v + (1 - b2) * grad * grad
            m_hat = self._m / (1 - b1**self._t)
            v_hat = self._v / (1 - b2**self._t)
            raw = self.value - s.lambda_lr * m_hat / (math.sqrt(v_hat) + ADAM_EPS)
        upper = math.inf if s.lagrangian_upper_bound is None else s.lagrangian_upper_bound
        self.value = min(max(raw, 0.0), upper)
        return self.value

    def state_dict(self) -> dict[str, Any]:
        """λ and Adam's moments."""
        return {"value": self.value, "m": self._m, "v": self._v, "t": self._t}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        :param state: a state from :meth:`state_dict`.
        """
        self.value, self._m, self._v = float(state["value"]), float(state["m"]), float(state["v"])
        self._t = int(state["t"])


class PIDLagrange:
    """OmniSafe's ``PIDLagrangian`` on :class:`agents.training.lagrangian.Multiplier`'s ``pid``
    rule.

    :param settings: OmniSafe's gains and options.
    :param cost_limit: ``d`` >= 0, in cost per episode.
    """

    def __init__(self, settings: PIDLagrangeSettings, cost_limit: float) -> None:
        self.settings = settings
        self.cost_limit = _check_cost("cost_limit", cost_limit)
        self._rule = Multiplier(settings.multiplier_settings(), self.cost_limit)
        # OmniSafe's penalty is 0 until the first update; its integral starts at the init value
        self.value = 0.0

    def update(self, episode_cost: float) -> float:
        """One PID step from the epoch's mean episode cost.

        :param episode_cost: ``J_c``, finite and >= 0.
        :return: the new λ (>= 0).
        :raises AgentInputError: for a negative or non-finite cost.
        """
        self.value = self._rule.update(_check_cost("episode_cost", episode_cost))
        return self.value

    def state_dict(self) -> dict[str, Any]:
        """λ and the PID memory."""
        return {"value": self.value, "rule": self._rule.state_dict()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        :param state: a state from :meth:`state_dict`.
        """
        self._rule.load_state_dict(state["rule"])
        self.value = float(state["value"])


#: The arms of this module and their multiplier.
MULTIPLIER_ARMS = ("ppo_lag", "cppo_pid")


def settings_class(arm: str) -> type[GradientLagrangeSettings] | type[PIDLagrangeSettings]:
    """The settings dataclass of an arm's multiplier.

    :param arm: ``"ppo_lag"`` or ``"cppo_pid"``.
    :return: its class.
    :raises AgentInputError: for another arm.
    """
    if arm == "ppo_lag":
        return GradientLagrangeSettings
    if arm == "cppo_pid":
        return PIDLagrangeSettings
    raise AgentInputError(f"arm must be one of {list(MULTIPLIER_ARMS)}, got {arm!r}")


def make_multiplier(
    arm: str, settings: Mapping[str, Any] | None, cost_limit: float
) -> GradientLagrange | PIDLagrange:
    """The multiplier of an arm from its YAML entry.

    :param arm: ``"ppo_lag"`` or ``"cppo_pid"``.
    :param settings: the arm's YAML mapping (None: OmniSafe's defaults).
    :param cost_limit: ``d`` >= 0, in cost per episode.
    :return: the multiplier.
    :raises AgentInputError: for another arm, an unknown key or a value out of range.
    """
    parsed = settings_class(arm).from_mapping(settings)
    if isinstance(parsed, GradientLagrangeSettings):
        return GradientLagrange(parsed, cost_limit)
    return PIDLagrange(parsed, cost_limit)
