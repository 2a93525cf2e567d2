"""Parameters of ``SafeExo-v0``, validated once for the single and the vector env.

Also the checks of the reset options' values (:func:`check_kh`, :func:`check_state`), the
observation space, and what the env tells a shield (:func:`control_interface`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from gymnasium import spaces

from safe_exo_env import exo
from safe_exo_env.dynamics import substeps_needed
from safe_exo_env.errors import EnvConfigError, InvalidResetOptionError
from safe_exo_env.references import ReferenceGenerator, make_reference
from safe_exo_env.schedules import KhSchedule, as_schedule
from shields.field_kinds import check_field_kinds
from shields.interface import ControlInterface, LinearActionMap, ObsOutputMap

#: Observed ``y`` is clipped at this multiple of ``max(y_max, u_max)`` (from rest ``|y| <= ū``:
#: DC gain 1) so the observation space has finite bounds; reward, cost and info use the
#: unclipped value.
OBS_Y_FACTOR = 10.0


def _positive(name: str, value: float) -> float:
    v = float(value)  # a real number: ExoConfig holds its fields to their types first
    if not (math.isfinite(v) and v > 0.0):
        raise EnvConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class ExoConfig:
    """Parameters of ``SafeExo-v0`` (validated; shared by the single and the vector env).

    Each parameter annotated with one type is held to it first
    (:func:`shields.field_kinds.check_field_kinds`: ``terminate_on_violation="false"`` is an
    :class:`EnvConfigError`, not ``True``), then to its range.

    The defaults are the plant and limits of Section V (:mod:`safe_exo_env.exo`).

    :param me: exoskeleton mass.
    :param be: damping.
    :param kh_range: human stiffness interval.
    :param kh: fixed true stiffness (inside ``kh_range``); ``None`` draws one per episode.
    :param u_max: actuator limit ``ū``.
    :param y_max: contact-force limit.
    :param ydot_max: force-rate limit.
    :param dt: control period in seconds.
    :param substeps: sub-samples per step for the constraint check; ``None``: enough for
        :data:`~safe_exo_env.dynamics.CHECK_TOLERANCE` (:func:`substeps_needed`).
    :param reference: a name of :data:`~safe_exo_env.references.REFERENCES` or a generator.
    :param preview: future times (s) at which the reference is also observed.
    :param history: number of past ``y`` and ``u`` samples in the observation.
    :param action_penalty: weight ``λ`` of ``a²`` in the reward.
    :param terminate_on_violation: end the episode at the first step with ``cost > 0``.
    :param kh_schedule: a time-varying true stiffness inside ``kh_range``
        (:class:`~safe_exo_env.schedules.KhSchedule` or a dict of its fields), outside the
        paper's assumption of constant parameters; ``None``: constant within an episode.
    """

    me: float = exo.PAPER_ME
    be: float = exo.PAPER_BE
    kh_range: tuple[float, float] = exo.PAPER_KH_RANGE
    kh: float | None = None
    u_max: float = exo.PAPER_U_MAX
    y_max: float = exo.PAPER_Y_MAX
    ydot_max: float = exo.PAPER_YDOT_MAX
    dt: float = 0.02
    substeps: int | None = None
    reference: str | ReferenceGenerator = "multisine"
    preview: tuple[float, ...] = (0.2, 0.5, 1.0)
    history: int = 0
    action_penalty: float = 0.01
    terminate_on_violation: bool = False
    kh_schedule: KhSchedule | Mapping[str, Any] | None = None
    generator: ReferenceGenerator = field(init=False, repr=False)
    preview_steps: tuple[int, ...] = field(init=False, repr=False)
    #: Clip level of the observed ``y / y_max`` (12 with the defaults, :data:`OBS_Y_FACTOR`).
    obs_y_bound: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        check_field_kinds(self, EnvConfigError)
        put = object.__setattr__
        for name in ("me", "be", "u_max", "y_max", "ydot_max", "dt"):
            put(self, name, _positive(name, getattr(self, name)))
        try:
            lo, hi = (float(v) for v in self.kh_range)
        except (TypeError, ValueError):
            raise EnvConfigError(
                f"kh_range must be a pair (lo, hi) with 0 < lo <= hi, got {self.kh_range!r}"
            ) from None
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
            raise EnvConfigError(
                f"kh_range must be a pair (lo, hi) with 0 < lo <= hi, got {self.kh_range!r}"
            )
        put(self, "kh_range", (lo, hi))
        if self.kh is not None:
            put(self, "kh", check_kh(self.kh, self.kh_range, error=EnvConfigError, name="kh"))
        if self.substeps is None:
            m = substeps_needed(
                self.dt, self.me, self.be, hi, self.u_max, self.y_max, self.ydot_max
            )
            put(self, "substeps", m)
        elif self.substeps < 1:  # an integer: check_field_kinds
            raise EnvConfigError(f"substeps must be an int >= 1 or None, got {self.substeps!r}")
        put(self, "substeps", int(self.substeps))
        put(self, "generator", make_reference(self.reference))
        try:
            offsets = tuple(float(d) for d in self.preview)
        except (TypeError, ValueError):
            raise EnvConfigError(
                f"preview must be a sequence of times in seconds, got {self.preview!r}"
            ) from None
        steps = []
        for d in offsets:
            s = round(d / self.dt) if math.isfinite(d) else 0
            if s < 1:
                raise EnvConfigError(
                    f"preview offsets must be finite and >= dt/2 = {self.dt / 2} s, got {d!r} "
                    f"in preview={self.preview!r}"
                )
            steps.append(s)
        put(self, "preview", offsets)
        put(self, "preview_steps", tuple(steps))
        if self.history < 0:  # an integer: check_field_kinds
            raise EnvConfigError(f"history must be an int >= 0, got {self.history!r}")
        put(self, "history", int(self.history))
        lam = float(self.action_penalty)
        if not (math.isfinite(lam) and lam >= 0.0):
            raise EnvConfigError(f"action_penalty must be finite and >= 0, got {lam!r}")
        put(self, "action_penalty", lam)
        put(self, "terminate_on_violation", bool(self.terminate_on_violation))
        put(self, "kh_schedule", as_schedule(self.kh_schedule))
        if self.kh_schedule is not None and self.kh is not None:
            raise EnvConfigError(
                f"kh = {self.kh!r} fixes a constant stiffness and kh_schedule = "
                f"{self.kh_schedule!r} makes it vary: give one of them"
            )
        put(self, "obs_y_bound", OBS_Y_FACTOR * max(self.y_max, self.u_max) / self.y_max)

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> ExoConfig:
        """The parameters from an env's keyword arguments, refusing unknown names.

        :param kwargs: keywords among the fields of :class:`ExoConfig`.
        :raises EnvConfigError: naming the unknown keywords and listing the valid ones.
        """
        valid = [f.name for f in fields(cls) if f.init]
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise EnvConfigError(
                f"unknown SafeExo-v0 argument(s) {unknown}: the env takes render_mode, "
                f"max_episode_steps and the ExoConfig fields {valid}"
            )
        return cls(**kwargs)

    @property
    def is_paper_plant(self) -> bool:
        """The plant and limits of Section V, for which a certificate ships with the package."""
        return exo.is_paper_plant(
            self.me, self.be, self.kh_range, self.u_max, self.y_max, self.ydot_max
        )

    @property
    def obs_dim(self) -> int:
        """Length of the observation vector, ``3 + P + 2H``."""
        return 3 + len(self.preview_steps) + 2 * self.history

    def observation_space(self) -> spaces.Box:
        """The observation space, the layout of :class:`safe_exo_env.env.SafeExoEnv`."""
        p, h = len(self.preview_steps), self.history
        rb = self.generator.bound / self.y_max
        yb = self.obs_y_bound
        high = np.concatenate([[yb, 1.0], np.full(1 + p, rb), np.full(h, yb), np.ones(h)]).astype(
            np.float32
        )
        return spaces.Box(-high, high, dtype=np.float32)


def check_max_episode_steps(value: object) -> int | None:
    """A truncation horizon inside the env: ``None`` or an int ``>= 1``.

    :param value: the candidate ``max_episode_steps``.
    :raises EnvConfigError: otherwise.
    """
    if value is None:
        return None
    if not (isinstance(value, int | np.integer) and value >= 1):
        raise EnvConfigError(f"max_episode_steps must be None or an int >= 1, got {value!r}")
    return int(value)


def check_render_mode(value: object, modes: list[str]) -> str | None:
    """A render mode: ``None`` or one of ``modes``.

    :param value: the candidate ``render_mode``.
    :param modes: the env's ``metadata["render_modes"]``.
    :raises EnvConfigError: otherwise.
    """
    if value is not None and value not in modes:
        raise EnvConfigError(f"render_mode must be None or one of {modes}, got {value!r}")
    return value  # type: ignore[return-value]


def check_kh(
    value: object,
    kh_range: tuple[float, float],
    *,
    error: type[Exception] = InvalidResetOptionError,
    name: str = "options['kh']",
) -> float:
    """A true stiffness: a finite number inside the interval.

    :param value: the candidate.
    :param kh_range: the admissible interval.
    :param error: the exception class raised on a bad value.
    :param name: how the message names the value.
    :raises Exception: ``error`` (by default :class:`InvalidResetOptionError`) if
        ``value`` is not a finite number inside ``kh_range``.
    """
    try:
        kh = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise error(f"{name} must be a number in kh_range {kh_range}, got {value!r}") from None
    if not (math.isfinite(kh) and kh_range[0] <= kh <= kh_range[1]):
        raise error(f"{name} must be finite and inside kh_range {kh_range}, got {value!r}")
    return kh


def check_state(value: object, name: str = "options['state']") -> np.ndarray:
    """A true initial state ``x0 = (y, ẏ + (be/me) y)``: shape (2,), finite.

    :param value: the candidate.
    :param name: how the message names the value.
    :raises InvalidResetOptionError: if ``value`` is not a finite array of shape (2,).
    """
    try:
        x = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidResetOptionError(
            f"{name} must be a finite array of shape (2,), got {value!r}"
        ) from None
    if x.shape != (2,) or not np.all(np.isfinite(x)):
        raise InvalidResetOptionError(
            f"{name} must be a finite array of shape (2,) (canonical coordinates "
            f"x1 = y, x2 = ẏ + (be/me) y), got {value!r}"
        )
    return x


_RESET_KEYS = frozenset({"kh", "state"})


def parse_reset_options(
    options: dict[str, Any] | None, cfg: ExoConfig, num_envs: int | None = None
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(kh (N,) or None, x0 (N, 2) or None)`` from ``reset(options=...)``, validated.

    The single env (``num_envs=None``, ``N = 1``) takes ``{"kh": number, "state": (2,)}``; the
    vector env takes a number or ``num_envs`` stiffnesses and a state of shape ``(2,)`` (for
    every sub-env) or ``(num_envs, 2)``.

    :param options: the ``options`` argument of ``reset``.
    :param cfg: the env's parameters (``kh_range``).
    :param num_envs: number of sub-envs, ``None`` for the single env.
    :raises InvalidResetOptionError: naming the bad key, entry and value.
    """
    if options is None:
        return None, None
    if not isinstance(options, dict) or not set(options) <= _RESET_KEYS:
        raise InvalidResetOptionError(
            f"options must be a dict with keys among {sorted(_RESET_KEYS)}, got {options!r}"
        )
    single = num_envs is None
    n = 1 if single else int(num_envs)  # type: ignore[arg-type]
    kh = x0 = None
    if "kh" in options:
        value = options["kh"]
        if single:
            kh = np.array([check_kh(value, cfg.kh_range)])
        else:
            raw = np.asarray(value, dtype=object)
            if raw.ndim == 0:
                raw = np.full(n, value, dtype=object)
            if raw.shape != (n,):
                raise InvalidResetOptionError(
                    f"options['kh'] must be a number or an array of shape ({n},), got {value!r}"
                )
            kh = np.array(
                [check_kh(v, cfg.kh_range, name=f"options['kh'][{i}]") for i, v in enumerate(raw)]
            )
    if "state" in options:
        value = options["state"]
        if single:
            x0 = check_state(value)[None]
        else:
            s = np.asarray(value, dtype=object)
            if s.shape == (2,):
                s = np.broadcast_to(s, (n, 2))
            if s.shape != (n, 2):
                raise InvalidResetOptionError(
                    f"options['state'] must have shape (2,) or ({n}, 2), got {value!r}"
                )
            x0 = np.stack([check_state(r, name=f"options['state'][{i}]") for i, r in enumerate(s)])
    return kh, x0


def control_interface(cfg: ExoConfig) -> ControlInterface:
    """What a controller may assume: the stiffness *interval*, ``dt``, ``ū``, the maps, the
    limits the env checks and how its episodes start.

    The limits are ``|y| <= y_max`` and ``|ẏ| <= ẏ_max`` as rows of ``|f x| <= 1`` in the
    canonical coordinates (``ẏ = x2 − (be/me) x1``), so a shield refuses a certificate that does
    not keep the state inside them. Every episode the env starts by itself is at rest
    (``x(0) = 0``); ``reset(options={"state": x0})`` sets another start.

    :param cfg: the env's parameters.
    """
    rate = cfg.be / cfg.me
    lo, hi = (float(v) for v in cfg.kh_range)
    return ControlInterface(
        plant=exo.exo_plant(cfg.kh_range, me=cfg.me, be=cfg.be),
        dt=cfg.dt,
        u_max=cfg.u_max,
        action_map=LinearActionMap(cfg.u_max),
        output_map=ObsOutputMap(index=0, scale=cfg.y_max),
        certificate=exo.shipped_certificate() if cfg.is_paper_plant else None,
        limits=[[1.0 / cfg.y_max, 0.0], [-rate / cfg.ydot_max, 1.0 / cfg.ydot_max]],
        reset_state_key="state",
        starts_at_rest=True,
        segment_parameter=("kh", lo, hi) if lo < hi else None,
    )
