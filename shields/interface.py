"""What a controller may assume about an env: the contract between an env and a shield.

An env that wants to be shielded without arguments exposes ``shield_interface() ->
ControlInterface``. Any other env can be shielded by passing the same pieces explicitly.
Nothing here carries the true state or the true parameters: only the uncertain plant, the
period, the input bound and the maps between actions, forces and observations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from shields.errors import ShieldConfigError
from shields.plant import UncertainPlant


@dataclass(frozen=True)
class LinearActionMap:
    """``u = scale * action + offset`` (batched); the inverse maps a force back to an action."""

    scale: float
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.scale) or self.scale == 0.0 or not np.isfinite(self.offset):
            raise ShieldConfigError(
                f"action map needs a finite non-zero scale and finite offset, got "
                f"scale={self.scale!r}, offset={self.offset!r}"
            )

    # Plain arithmetic, so that floats and arrays alike go through the one rule.
    def to_u(self, action: Any) -> Any:
        """The force of an action.

        :param action: a float, or an array of them.
        """
        u = action * self.scale
        # an offset of 0 (the common case) changes nothing but the sign of a zero force
        return u if self.offset == 0.0 else u + self.offset

    def to_action(self, u: Any) -> Any:
        """The action of a force.

        :param u: a float, or an array of them.
        """
        return (u if self.offset == 0.0 else u - self.offset) / self.scale  # u - 0.0 is u


@dataclass(frozen=True)
class ObsOutputMap:
    """``y = scale * obs[..., index]``: where the measured output sits in an observation."""

    index: int
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.scale) or self.scale == 0.0:
            raise ShieldConfigError(f"output map needs a finite non-zero scale, got {self.scale!r}")

    def to_y(self, obs: np.ndarray) -> Any:
        """The measured output in an observation, in float64.

        :param obs: one observation ``(d,)`` (the output is a Python float) or a batch
            ``(N, d)`` (an array ``(N,)``).
        """
        y = np.asarray(obs)[..., self.index]  # only this column is converted
        if y.ndim == 0:
            return float(y) * self.scale
        y = np.asarray(y, dtype=float)
        return y if self.scale == 1.0 else y * self.scale  # x * 1.0 == x, bit for bit


@dataclass(frozen=True)
class ControlInterface:
    """Everything a shield needs from an env, and nothing that a real controller lacks.

    :param plant: the uncertain plant polytope (the parameter *range*, never the true value).
    :param dt: control period ``h`` in seconds; the action is held over it (ZOH).
    :param u_max: actuator limit ``ū``.
    :param action_map: action <-> force ``u``.
    :param output_map: observation -> measured output ``y``.
    :param certificate_path: a certificate file synthesized for this plant, if the env ships one.
    :param limits: the env's state constraints as rows ``f_i`` of ``|f_i x| ≤ 1`` (28), in the
        plant's observable canonical coordinates; a shield refuses a certificate whose
        ``Ω_c`` does not lie inside them. None: the env declares no limits.
    :param reset_state_key: the ``reset(options=...)`` key, if any, that sets the initial state
        ``x(0)`` in those coordinates; a shield reads it to refuse starts outside ``Ω_c``.
    :param starts_at_rest: every episode the env starts by itself begins at ``x(0) = 0``. With
        the estimator's filters started at zero its initial error is ``x(0)``, so a shield may
        then use ``ε̄0 = 0`` instead of "anywhere in ``Ω_c``" (``ε̄0 = 1``).
    """

    plant: UncertainPlant
    dt: float
    u_max: float
    action_map: LinearActionMap
    output_map: ObsOutputMap
    certificate_path: Path | None = None
    limits: np.ndarray | None = None
    reset_state_key: str | None = None
    starts_at_rest: bool = False

    def __post_init__(self) -> None:
        if not np.isfinite(self.dt) or self.dt <= 0.0:
            raise ShieldConfigError(f"dt must be finite and > 0, got {self.dt!r}")
        if not np.isfinite(self.u_max) or self.u_max <= 0.0:
            raise ShieldConfigError(f"u_max must be finite and > 0, got {self.u_max!r}")
        if self.limits is not None:
            rows = np.array(self.limits, dtype=float).reshape(-1, self.plant.order)
            if not np.all(np.isfinite(rows)):
                raise ShieldConfigError(f"limits must be finite rows, got {self.limits!r}")
            rows.setflags(write=False)
            object.__setattr__(self, "limits", rows)


#: Wrappers that change neither actions nor observations (nor the episode's start), so an
#: interface read from ``env.unwrapped`` still describes what passes through them.
TRANSPARENT_WRAPPERS: tuple[type, ...] = (
    gym.wrappers.TimeLimit,
    gym.wrappers.OrderEnforcing,
    gym.wrappers.PassiveEnvChecker,
    gym.wrappers.RecordEpisodeStatistics,
    gym.wrappers.vector.RecordEpisodeStatistics,
    gym.wrappers.vector.DictInfoToList,
)


def _is_transparent(wrapper: Any) -> bool:
    # A user's wrapper that passes actions and observations through unchanged may say so.
    return isinstance(wrapper, TRANSPARENT_WRAPPERS) or bool(
        getattr(type(wrapper), "shield_transparent", False)
    )


def check_wrappers(env: Any) -> None:
    """Refuse wrappers between the shield and ``env.unwrapped`` that may change what passes.

    The interface an env declares describes its own actions and observations. A wrapper above
    it that changes either (any action or observation wrapper, or one that overrides ``step``,
    ``reset``, ``action_space`` or ``observation_space``) would make the shield check and send
    actions in one space and read outputs in another, which voids the guarantee. The wrappers
    of :data:`TRANSPARENT_WRAPPERS` are fine, and so is a wrapper class that sets
    ``shield_transparent = True`` (it promises to pass both through unchanged).

    :param env: the env (or vector env) handed to the shield.
    :raises ShieldConfigError: naming the first wrapper that is not transparent.
    """
    layer = env
    while hasattr(layer, "env") and layer is not layer.unwrapped:
        if not _is_transparent(layer):
            raise ShieldConfigError(
                f"{type(layer).__name__} sits between the shield and "
                f"{type(layer.unwrapped).__name__}: it may change actions or observations, so "
                "the control interface the env declares no longer describes what the shield "
                "sees. Shield the env first and wrap the shield (e.g. "
                f"{type(layer).__name__}(BarrierShield(env))), or pass interface= (or both "
                "action_map= and output_map=) for the wrapped spaces explicitly; a wrapper that "
                "passes both through unchanged may set shield_transparent = True"
            )
        layer = layer.env
    base = env.unwrapped
    if callable(getattr(base, "shield_interface", None)) or not hasattr(base, "num_envs"):
        return
    # A vector env of sub-envs (SyncVectorEnv, AsyncVectorEnv): the interface comes from the
    # sub-envs, so their own wrappers matter too.
    subs = getattr(base, "envs", None)
    if subs is None:
        if callable(getattr(base, "call", None)):
            raise ShieldConfigError(
                f"{type(base).__name__} runs its sub-envs in other processes, so the shield "
                "cannot check the wrappers between them and their declared interface; use a "
                "native vector env (vectorization_mode='vector_entry_point') or a "
                "SyncVectorEnv, or pass interface= explicitly"
            )
        return
    for sub in subs:
        check_wrappers(sub)


def declared_interface(env: Any) -> ControlInterface | None:
    """What ``env`` declares through ``shield_interface()``, or None.

    A vector env that does not declare one itself (``SyncVectorEnv``, ``AsyncVectorEnv``)
    declares its sub-envs' interface, provided they all declare the same one.

    :param env: a Gymnasium env or vector env.
    :raises ShieldConfigError: when the sub-envs of a vector env declare different interfaces.
    """
    provider = getattr(env.unwrapped, "shield_interface", None)
    if callable(provider):
        return provider()
    call = getattr(env.unwrapped, "call", None)
    if not callable(call) or not hasattr(env.unwrapped, "num_envs"):
        return None
    try:
        found = list(call("shield_interface"))
    except AttributeError:
        return None
    if not found or not all(isinstance(f, ControlInterface) for f in found):
        return None
    first = found[0]
    for i, other in enumerate(found[1:], start=1):
        same = (other.dt, other.u_max, other.action_map, other.output_map) == (
            first.dt,
            first.u_max,
            first.action_map,
            first.output_map,
        ) and other.plant.same_polytope(first.plant)
        if not same:
            raise ShieldConfigError(
                f"sub-env {i} of the vector env declares another shield interface than sub-env "
                f"0 ({other} vs {first}); shield each sub-env alone or pass interface= explicitly"
            )
    return first


def resolve_interface(
    env: Any,
    *,
    interface: ControlInterface | None = None,
    plant: UncertainPlant | None = None,
    dt: float | None = None,
    u_max: float | None = None,
    action_map: LinearActionMap | None = None,
    output_map: ObsOutputMap | None = None,
) -> ControlInterface:
    """The env's :class:`ControlInterface`, with every explicitly passed piece taking over.

    :param env: a Gymnasium env or vector env; its ``unwrapped.shield_interface()`` is used
        when it has one.
    :param interface: a whole interface replacing the env's.
    :param plant: the uncertain plant.
    :param dt: the control period (s).
    :param u_max: the actuator limit.
    :param action_map: action ↔ force map.
    :param output_map: observation → output map.
    :raises ShieldConfigError: when a piece is neither passed nor declared by the env.
    """
    base = interface if interface is not None else declared_interface(env)
    if interface is None and (action_map is None or output_map is None):
        check_wrappers(env)
    own_dt = getattr(env.unwrapped, "dt", None)
    declared_dt = getattr(base, "dt", None)
    for label, other in (
        ("the env's dt attribute", own_dt),
        ("its control interface", declared_dt),
    ):
        if dt is not None and other is not None and not math.isclose(dt, other, rel_tol=1e-12):
            raise ShieldConfigError(
                f"dt={dt!r} was passed but {label} says the control period is {other!r} s: "
                "a shield told another period than the env's is not sound; drop dt= or "
                "make the env step at that period"
            )
    pieces = {
        "plant": plant if plant is not None else getattr(base, "plant", None),
        "dt": dt if dt is not None else getattr(base, "dt", None),
        "u_max": u_max if u_max is not None else getattr(base, "u_max", None),
        "action_map": action_map if action_map is not None else getattr(base, "action_map", None),
        "output_map": output_map if output_map is not None else getattr(base, "output_map", None),
    }
    missing = [name for name, value in pieces.items() if value is None]
    if missing:
        raise ShieldConfigError(
            f"the env {env.unwrapped.__class__.__name__} has no shield_interface(), so pass "
            f"{', '.join(missing)} explicitly"
        )
    return ControlInterface(
        **pieces,
        certificate_path=getattr(base, "certificate_path", None),
        limits=getattr(base, "limits", None),
        reset_state_key=getattr(base, "reset_state_key", None),
        starts_at_rest=bool(getattr(base, "starts_at_rest", False)),
    )
