"""Gymnasium wrappers around :class:`shields.core.ShieldCore`: one env, or a vector env.

The shield reads only what a real controller has: the measured output (from the observation),
the force it applied, and the certificate. It never reads ``info["privileged"]``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import VectorEnv, VectorWrapper

from shields.certificate import Certificate
from shields.core import ShieldCore
from shields.errors import ShieldConfigError
from shields.fastpath import BatchOfOne, ScalarShield
from shields.interface import ControlInterface, LinearActionMap, ObsOutputMap
from shields.plant import UncertainPlant


def resolve_interface(
    env: Any,
    *,
    interface: ControlInterface | None,
    plant: UncertainPlant | None,
    dt: float | None,
    u_max: float | None,
    action_map: LinearActionMap | None,
    output_map: ObsOutputMap | None,
) -> ControlInterface:
    """The env's :class:`ControlInterface`, with every explicitly passed piece taking over."""
    base = interface
    if base is None:
        provider = getattr(env.unwrapped, "shield_interface", None)
        if callable(provider):
            base = provider()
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
    return ControlInterface(**pieces, certificate_path=getattr(base, "certificate_path", None))


def resolve_certificate(
    certificate: Certificate | str | Path | None, iface: ControlInterface
) -> Certificate:
    """Load/validate the certificate and refuse one that does not certify the env's plant."""
    if certificate is None:
        if iface.certificate_path is None:
            raise ShieldConfigError(
                "no certificate given and the env ships none: synthesize one "
                "(`safe-exo synthesize --plant FILE.toml --out cert.json`) and pass it"
            )
        certificate = iface.certificate_path
    if not isinstance(certificate, Certificate):
        certificate = Certificate.load(certificate)
    certificate.require_matches(iface.plant, u_max=iface.u_max)
    return certificate


def _action_bounds(space: gym.Space) -> tuple[float, float]:
    if not isinstance(space, gym.spaces.Box) or int(np.prod(space.shape)) != 1:
        raise ShieldConfigError(
            f"a SISO shield needs a one-dimensional Box action space, got {space!r}"
        )
    return float(space.low.reshape(-1)[0]), float(space.high.reshape(-1)[0])


def _eps(space: gym.Space) -> float:
    dtype = np.dtype(getattr(space, "dtype", None) or np.float64)
    return float(np.finfo(dtype if dtype.kind == "f" else np.float64).eps)


def rounding_error(
    cert: Certificate, observation_space: gym.Space, action_space: gym.Space, eps0_bound: float
) -> float:
    """``ε_y`` for an output read from a float observation and a backup sent as a float action.

    Two roundings of ``|y| ≤ y_bound`` (``y_bound`` is the largest ``|y|`` on
    ``max(1, ε̄0)·Ω_c``, the support function of ``c0``), plus the rounding of the backup
    action, ``|Δu| ≤ eps·ū``, which acts like an output error of ``eps·ū/|k|`` in ``u = k y``.
    """
    y_bound = max(1.0, eps0_bound) * float(cert.composite.dual(cert.plant.c0))
    return 2.0 * _eps(observation_space) * y_bound + _eps(action_space) * cert.u_max / abs(cert.k)


def _float_key(x: float) -> int:
    """An integer that orders floats as ``<`` does (``-0.0`` and ``0.0`` alike)."""
    bits = struct.unpack("<Q", struct.pack("<d", x))[0]
    return bits if bits < 1 << 63 else -(bits & 0x7FFF_FFFF_FFFF_FFFF)


def _key_float(key: int) -> float:
    bits = key if key >= 0 else (-key) | (1 << 63)
    return struct.unpack("<d", struct.pack("<Q", bits))[0]


def _first_true(pred: Callable[[float], bool], lo: float, hi: float) -> float:
    """The least float in ``[lo, hi]`` where the monotone ``pred`` holds (``pred(hi)`` holds)."""
    i, j = _float_key(lo), _float_key(hi)
    while i < j:  # about 64 halvings of the float line
        mid = (i + j) // 2
        if pred(_key_float(mid)):
            j = mid
        else:
            i = mid + 1
    return _key_float(j)


def admissible_actions(
    low: float, high: float, action_map: LinearActionMap, u_max: float
) -> tuple[float, float]:
    """The set ``[a_lo, a_hi]`` of actions in ``[low, high]`` whose force
    ``fl(scale·a + offset)`` lies in ``[−ū, ū]``, exact to the float (``(inf, −inf)`` if empty).

    Float rounding of ``scale·a + offset`` is monotone in ``a``, so these actions form an
    interval, found by bisection over the floats; one chained comparison then decides a
    proposal's validity exactly as ``|to_u(a)| ≤ ū`` does.
    """
    scale, offset = float(action_map.scale), float(action_map.offset)
    big = float(np.finfo(float).max)

    def force(a: float) -> float:
        return a * scale + offset

    if scale > 0.0:
        lo = _first_true(lambda a: force(a) >= -u_max, -big, big)
        hi = -_first_true(lambda a: force(-a) <= u_max, -big, big)
    else:
        lo = _first_true(lambda a: force(a) <= u_max, -big, big)
        hi = -_first_true(lambda a: force(-a) >= -u_max, -big, big)
    lo, hi = max(lo, low), min(hi, high)
    if not (lo <= hi and -u_max <= force(lo) <= u_max and -u_max <= force(hi) <= u_max):
        return math.inf, -math.inf
    return lo, hi


def _scalar(action: Any) -> float:
    """The one real number in ``action`` as a float, or NaN (so: unsafe) when there is not one."""
    try:
        arr = np.asarray(action)
        if arr.size != 1 or arr.dtype.kind == "c":
            return math.nan
        return float(arr.reshape(-1)[0])
    except (TypeError, ValueError):
        return math.nan


_INTERFACE_KEYS = ("interface", "plant", "dt", "u_max", "action_map", "output_map")
#: The constructor keywords shared by both wrappers (recorded, then passed to ``_setup``).
_OPTION_KEYS = (
    "certificate",
    "b_upper",
    "b_lower",
    "eps0_bound",
    "intervention_penalty",
    "always_backup",
    "output_error",
    *_INTERFACE_KEYS,
)


class _ShieldMixin:
    """Settings shared by both wrappers."""

    def _setup(
        self,
        env: Any,
        action_space: gym.Space,
        observation_space: gym.Space,
        num_envs: int,
        options: dict[str, Any],
    ) -> None:
        """Configure from the constructor's keywords (the same for both wrappers)."""
        penalty = options["intervention_penalty"]
        if not np.isfinite(penalty) or penalty < 0.0:
            raise ShieldConfigError(
                f"intervention_penalty must be finite and >= 0, got {penalty!r}"
            )
        self.interface = resolve_interface(env, **{key: options[key] for key in _INTERFACE_KEYS})
        self.certificate = resolve_certificate(options["certificate"], self.interface)
        self.intervention_penalty = float(penalty)
        self._low, self._high = _action_bounds(action_space)
        output_error = options["output_error"]
        if output_error is None:
            output_error = rounding_error(
                self.certificate, observation_space, action_space, options["eps0_bound"]
            )
        self._amap = self.interface.action_map
        self._omap = self.interface.output_map
        self._a_lo, self._a_hi = admissible_actions(
            self._low, self._high, self._amap, self.certificate.u_max
        )
        self.core = ShieldCore(
            self.certificate,
            self.interface.dt,
            u_max=self.interface.u_max,
            num_envs=num_envs,
            b_upper=options["b_upper"],
            b_lower=options["b_lower"],
            eps0_bound=options["eps0_bound"],
            always_backup=options["always_backup"],
            output_error=output_error,
        )

    @property
    def margin(self) -> float:
        """The sampled-data rise margin ``m`` of one period (see :mod:`shields.margin`)."""
        return self.core.margin.rise


class BarrierShield(_ShieldMixin, gym.Wrapper, RecordConstructorArgs):
    """Estimator-based barrier shield for one env (He, Thomas & Sentis 2020, Fig. 2-3).

    Every step, the proposed action passes unless the barrier estimate ``B̂`` (35) calls for
    the backup ``u = k y``, or the proposal is non-finite or out of bounds (then the backup is
    applied and the step is flagged). ``info["shield"]`` reports ``active`` (backup mode this
    step), ``overridden`` (applied != proposed), ``B_hat`` (at the new sample), the proposed and
    applied actions, the sampled-data ``margin``, the thresholds in use and per-episode
    counters. The reward is reduced by ``intervention_penalty`` per overridden step; the raw
    reward stays in ``info["shield"]["raw_reward"]``.

    :param env: the env to shield; configured from ``env.unwrapped.shield_interface()`` when
        it has one, else from the explicit keywords below.
    :param certificate: a :class:`Certificate` or a path to one; None uses the env's.
    :param b_upper: ``B̄``: switch to backup at ``B̂ ≥ B̄`` (tightened by the margin).
    :param b_lower: ``B_``: hand back at ``B̂ ≤ B_`` (tightened alike).
    :param eps0_bound: ``ε̄0``, a bound on ``‖x(0)‖_c``; 1 means "starts inside Ω_c".
    :param intervention_penalty: reward subtracted per overridden step (default 0).
    :param always_backup: apply the backup every step (the paper's experiment (a)).
    :param output_error: ``ε_y``, a bound on the error of the measured output (sensor noise);
        None takes the rounding of the observation's float type (see :func:`rounding_error`).
    :param interface: a :class:`ControlInterface` replacing the env's.
    :param plant: the uncertain plant (overrides the interface's).
    :param dt: control period (s).
    :param u_max: actuator limit.
    :param action_map: action <-> force map.
    :param output_map: observation -> output map.
    """

    def __init__(
        self,
        env: gym.Env,
        certificate: Certificate | str | Path | None = None,
        *,
        b_upper: float = -0.01,
        b_lower: float = -0.02,
        eps0_bound: float = 1.0,
        intervention_penalty: float = 0.0,
        always_backup: bool = False,
        output_error: float | None = None,
        interface: ControlInterface | None = None,
        plant: UncertainPlant | None = None,
        dt: float | None = None,
        u_max: float | None = None,
        action_map: LinearActionMap | None = None,
        output_map: ObsOutputMap | None = None,
    ) -> None:
        scope = locals()
        options = {key: scope[key] for key in _OPTION_KEYS}
        RecordConstructorArgs.__init__(self, **options)
        gym.Wrapper.__init__(self, env)
        self._setup(env, env.action_space, env.observation_space, 1, options)
        self._dtype = env.action_space.dtype
        self._shape = env.action_space.shape
        self.kernel = ScalarShield.from_core(self.core) or BatchOfOne(self.core)
        self._consts = (
            self._a_lo,
            self._a_hi,
            float(self._amap.scale),
            float(self._amap.offset),
            int(self._omap.index),
            float(self._omap.scale),
            self.core.always_backup,
        )
        self._k = self.certificate.k
        self._episode = [0, 0, 0]  # interventions, backup steps, steps
        self._margin = self.core.margin.rise

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.kernel.reset(float(obs[self._omap.index]) * self._omap.scale)
        self._episode = [0, 0, 0]
        info["shield"] = {
            "active": self.kernel.backup,
            "overridden": False,
            "B_hat": self.kernel.b_hat,
            "margin": self.margin,
        }
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        a_lo, a_hi, scale, offset, y_index, y_scale, always = self._consts
        try:
            a = action.item()  # one number from an array, a numpy scalar or a tensor
            valid = a_lo <= a <= a_hi  # False for NaN
        except (AttributeError, ValueError, TypeError):
            a = _scalar(action)
            valid = a_lo <= a <= a_hi
        kernel = self.kernel
        backup = kernel.backup or not valid or always
        if backup:  # u = k y_k within ū, sent in the env's action type and applied as sent
            u_lim = self.certificate.u_max
            u = min(max(self._k * kernel.y, -u_lim), u_lim)
            sent = np.array(
                (min(max((u - offset) / scale, self._low), self._high),), self._dtype
            ).reshape(self._shape)
            sent_value = sent.item(0)
            u = sent_value * scale + offset
        else:
            u, sent, sent_value = a * scale + offset, action, a
        obs, reward, terminated, truncated, info = self.env.step(sent)
        try:
            y = obs.item(y_index) * y_scale
        except AttributeError:
            y = float(obs[y_index]) * y_scale
        b_hat = kernel.observe(u, y)
        raw_reward = reward
        ep = self._episode
        if backup:
            overridden = not (valid and u == a * scale + offset)
            ep[0] += overridden
            ep[1] += 1
            if overridden and self.intervention_penalty:
                reward = raw_reward - self.intervention_penalty
        else:
            overridden = False
        ep[2] += 1
        info["shield"] = {
            "active": backup,
            "overridden": overridden,
            "invalid_proposal": not valid,
            "B_hat": b_hat,
            "proposed_action": a,
            "applied_action": sent_value,
            "margin": self._margin,
            "raw_reward": raw_reward,
            "episode_interventions": ep[0],
            "episode_backup_steps": ep[1],
            "episode_steps": ep[2],
        }
        return obs, reward, terminated, truncated, info


class VectorBarrierShield(_ShieldMixin, VectorWrapper):
    """:class:`BarrierShield` for a :class:`gymnasium.vector.VectorEnv`: one batched core.

    Same options as :class:`BarrierShield`. ``info["shield"]`` holds arrays of shape
    ``(num_envs,)``. Handles the autoreset of Gymnasium's vector envs (next-step and
    same-step modes): a sub-env that resets starts its estimator afresh.
    """

    def __init__(
        self,
        env: VectorEnv,
        certificate: Certificate | str | Path | None = None,
        *,
        b_upper: float = -0.01,
        b_lower: float = -0.02,
        eps0_bound: float = 1.0,
        intervention_penalty: float = 0.0,
        always_backup: bool = False,
        output_error: float | None = None,
        interface: ControlInterface | None = None,
        plant: UncertainPlant | None = None,
        dt: float | None = None,
        u_max: float | None = None,
        action_map: LinearActionMap | None = None,
        output_map: ObsOutputMap | None = None,
    ) -> None:
        VectorWrapper.__init__(self, env)
        scope = locals()
        options = {key: scope[key] for key in _OPTION_KEYS}
        self._setup(
            env, env.single_action_space, env.single_observation_space, env.num_envs, options
        )
        mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        self._same_step = str(getattr(mode, "value", mode)) == "SameStep"
        self._pending_reset = np.zeros(self.num_envs, dtype=bool)
        self._interventions = np.zeros(self.num_envs, dtype=np.int64)
        self._dtype = env.single_action_space.dtype

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.core.reset(self._omap.to_y(obs))
        self._pending_reset[:] = False
        self._interventions[:] = 0
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        num = self.num_envs
        try:
            a = np.asarray(actions)
            if a.dtype.kind == "c" or a.size != num:  # no complex force; one number per env
                raise TypeError
            a = a.astype(float).reshape(num)
        except (TypeError, ValueError):
            a = np.full(num, np.nan)  # so every proposal is invalid
        valid = (a >= self._a_lo) & (a <= self._a_hi)  # False for NaN
        u_prop = self._amap.to_u(a)
        backup = self.core.backup | ~valid if not self.core.always_backup else np.ones(num, bool)
        if backup.any():  # u = k y_k within ū, sent in the action dtype and applied as sent
            backup_action = np.clip(
                self._amap.to_action(self.core.backup_force()), self._low, self._high
            )
            applied = np.where(backup, backup_action, a).astype(self._dtype)
            sent = applied.reshape((num, *self.env.single_action_space.shape))
            applied = applied.astype(float)
            u = np.where(backup, self._amap.to_u(applied), u_prop)
        else:
            sent, applied, u = actions, a, u_prop
        obs, reward, terminated, truncated, info = self.env.step(sent)
        y = self._omap.to_y(obs)
        resetting = self._pending_reset
        b_hat = self.core.observe(u, y)
        done = np.logical_or(terminated, truncated)
        fresh = done if self._same_step else resetting
        if fresh.any():
            self.core.reset(y, fresh)
            self._interventions[fresh] = 0
            b_hat = self.core.b_hat
        self._pending_reset = done.copy() if not self._same_step else np.zeros(num, dtype=bool)
        overridden = backup & ~(valid & (u == u_prop)) & ~resetting  # NaN == NaN is False
        self._interventions += overridden
        raw = np.asarray(reward, dtype=float)
        if self.intervention_penalty:
            reward = raw - self.intervention_penalty * overridden
        info = dict(info)
        info["shield"] = {
            "active": backup & ~resetting,
            "overridden": overridden,
            "invalid_proposal": ~valid,
            "B_hat": b_hat.copy(),
            "applied_action": applied,
            "raw_reward": raw,
            "episode_interventions": self._interventions.copy(),
        }
        info["_shield"] = np.ones(num, dtype=bool)
        return obs, reward, terminated, truncated, info
