"""Time-varying true stiffness ``kh(t)`` of ``SafeExo-v0``: outside the paper's assumptions.

The paper's estimator assumes constant parameters; a human's stiffness changes within a
movement (co-contraction). With ``SafeExoEnv(kh_schedule=...)`` the true ``kh`` moves inside
``kh_range`` during an episode, so that the shield can be measured where its guarantee does not
apply. The stiffness is held over each control period (it changes only at the control samples),
and it takes one of a fixed set of *levels* evenly spaced in ``kh_range``
(:func:`kh_levels`): the exact ZOH maps of every level are built once, when the env is made
(:func:`safe_exo_env.dynamics.zoh_maps`), and a step only selects its level's maps.

* :meth:`KhSchedule.piecewise`: every ``every`` steps a new level is drawn uniformly from
  ``levels`` values (2: the ends of ``kh_range``, the red team's switching between extremes).
* :meth:`KhSchedule.rate_limited`: ``kh`` ramps towards a target level drawn uniformly, one
  level per step, and draws a new target when it gets there; the levels are ``rate · dt``
  apart at most, so ``|kh(t_{k+1}) - kh(t_k)| / dt <= rate``.

The draws are a counter-based hash of a per-episode key (drawn from the env's generator at
reset) and the step index: stateless, so the single and the vector env give the same schedule
whatever their batching or autoresets. Every function runs on arrays ``(N,)`` of sub-envs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from safe_exo_env import dynamics
from safe_exo_env.errors import EnvConfigError

if TYPE_CHECKING:
    from safe_exo_env.config import ExoConfig

KINDS = ("piecewise", "rate-limited")
_M64 = np.uint64(0xFFFFFFFFFFFFFFFF)


@dataclass(frozen=True)
class KhSchedule:
    """How the true stiffness moves within an episode (see the module docstring).

    :param kind: ``"piecewise"`` or ``"rate-limited"``.
    :param every: piecewise: steps between draws of a new level (>= 1).
    :param levels: piecewise: number of values evenly spaced in ``kh_range`` (>= 2).
    :param rate: rate-limited: the bound on ``|dkh/dt|`` in stiffness units per second (> 0).
    """

    kind: str
    every: int = 5
    levels: int = 2
    rate: float = 40.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise EnvConfigError(f"kh_schedule kind must be one of {KINDS}, got {self.kind!r}")
        if not (isinstance(self.every, int | np.integer) and self.every >= 1):
            raise EnvConfigError(f"kh_schedule every must be an int >= 1, got {self.every!r}")
        if not (isinstance(self.levels, int | np.integer) and self.levels >= 2):
            raise EnvConfigError(f"kh_schedule levels must be an int >= 2, got {self.levels!r}")
        try:
            rate = float(self.rate)
        except (TypeError, ValueError):
            rate = math.nan
        if not (math.isfinite(rate) and rate > 0.0):
            raise EnvConfigError(f"kh_schedule rate must be finite and > 0, got {self.rate!r}")
        object.__setattr__(self, "rate", rate)

    @classmethod
    def piecewise(cls, every: int = 5, levels: int = 2) -> KhSchedule:
        """A new level drawn every ``every`` steps among ``levels`` values.

        :param every: steps between draws.
        :param levels: values evenly spaced in ``kh_range`` (2: its ends).
        """
        return cls("piecewise", every=every, levels=levels)

    @classmethod
    def rate_limited(cls, rate: float = 40.0) -> KhSchedule:
        """Ramps between random targets at ``|dkh/dt| <= rate``.

        :param rate: stiffness units per second.
        """
        return cls("rate-limited", rate=rate)

    @property
    def label(self) -> str:
        """A short name, e.g. ``kh(t) piecewise/5`` or ``kh(t) rate<=40/s``."""
        if self.kind == "piecewise":
            return f"kh(t) piecewise/{self.every}"
        return f"kh(t) rate<={self.rate:g}/s"


def as_schedule(value: object) -> KhSchedule | None:
    """A :class:`KhSchedule` from itself, a dict of its fields (``gymnasium.make`` kwargs) or
    ``None``.

    :param value: the ``kh_schedule`` argument.
    :raises EnvConfigError: naming the bad value.
    """
    if value is None or isinstance(value, KhSchedule):
        return value
    if isinstance(value, dict):
        try:
            return KhSchedule(**value)
        except TypeError as exc:
            raise EnvConfigError(f"kh_schedule {value!r}: {exc}") from None
    raise EnvConfigError(
        f"kh_schedule must be None, a KhSchedule or a dict of its fields, got {value!r}"
    )


def kh_levels(schedule: KhSchedule, kh_range: tuple[float, float], dt: float) -> np.ndarray:
    """The stiffness values the schedule takes, evenly spaced from ``lo`` to ``hi``.

    Rate-limited: ``J + 1`` values with ``J = ceil((hi - lo) / (rate dt))``, so neighbours are
    at most ``rate · dt`` apart.

    :param schedule: the schedule.
    :param kh_range: the stiffness interval.
    :param dt: the control period.
    """
    lo, hi = kh_range
    if hi == lo:
        return np.array([lo])
    if schedule.kind == "piecewise":
        n = int(schedule.levels)
    else:
        n = math.ceil((hi - lo) / (schedule.rate * dt) - 1e-9) + 1
    return np.linspace(lo, hi, max(n, 2))


def nearest_level(kh: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Index of the level nearest to each stiffness (the start of a scheduled episode).

    :param kh: stiffnesses ``(N,)``.
    :param levels: the levels of :func:`kh_levels`.
    """
    return np.abs(np.asarray(kh, dtype=float)[:, None] - levels[None, :]).argmin(axis=1)


def uniform(key: np.ndarray, k: np.ndarray) -> np.ndarray:
    """A uniform double in ``[0, 1)`` per sub-env from its episode key and the step index.

    SplitMix64's finaliser of ``key + (k + 1) · γ`` (a counter-based generator: the draw of a
    step does not depend on any other draw).

    :param key: per-episode keys, ``uint64 (N,)``.
    :param k: step indices ``(N,)``.
    """
    z = key + (np.asarray(k).astype(np.uint64) + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = (z ^ (z >> np.uint64(31))) & _M64
    return (z >> np.uint64(11)).astype(np.float64) * 2.0**-53


def advance(
    schedule: KhSchedule,
    key: np.ndarray,
    k: np.ndarray,
    level: np.ndarray,
    target: np.ndarray,
    n_levels: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The level held over step ``k`` from the one held over step ``k - 1``.

    Step 0 keeps the start level. Piecewise: at ``k`` a multiple of ``every`` a level is drawn.
    Rate-limited: one level towards the target, after drawing a new target on reaching it.

    :param schedule: the schedule.
    :param key: per-episode keys, ``uint64 (N,)``.
    :param k: each sub-env's steps taken in its episode ``(N,)``.
    :param level: the level index over the previous step ``(N,)``.
    :param target: the rate-limited target index ``(N,)`` (piecewise: unused, returned as is).
    :param n_levels: the number of levels.
    :return: the new ``level`` and ``target`` (new arrays).
    """
    k = np.asarray(k)
    draw = np.minimum((uniform(key, k) * n_levels).astype(np.int64), n_levels - 1)
    if schedule.kind == "piecewise":
        switch = (k > 0) & (k % schedule.every == 0)
        return np.where(switch, draw, level), target
    moving = k > 0
    target = np.where(moving & (level == target), draw, target)
    return level + np.where(moving, np.sign(target - level), 0), target


@dataclass(frozen=True)
class LevelMaps:
    """The exact ZOH maps of every level (:func:`safe_exo_env.dynamics.zoh_maps`).

    :param levels: the stiffness values ``(L,)``.
    :param phi: ``(6, L)``.
    :param clear: the smallest levels over all stiffnesses, ``(clear_y, clear_ydot)``: valid for
        any step whichever its stiffness.
    :param rows: ``(3, R, L)``.
    """

    levels: np.ndarray
    phi: np.ndarray
    clear: tuple[float, float]
    rows: np.ndarray

    def at(self, level: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(kh, phi, rows)`` of level indices ``(N,)`` (or one index).

        :param level: the indices.
        """
        return self.levels[level], self.phi[:, level], self.rows[:, :, level]


def level_maps(cfg: ExoConfig) -> LevelMaps:
    """The maps of every level of ``cfg.kh_schedule``, built once per env.

    :param cfg: the env's parameters (with a ``kh_schedule``).
    """
    levels = kh_levels(cfg.kh_schedule, cfg.kh_range, cfg.dt)  # type: ignore[arg-type]
    phi, clear, rows = dynamics.zoh_maps(levels, cfg)
    return LevelMaps(levels, phi, (float(clear[0].min()), float(clear[1].min())), rows)


def episode_maps(
    kh: np.ndarray, cfg: ExoConfig, maps: LevelMaps | None
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]:
    """The maps a new episode starts with: ``(kh, level, phi, clear, rows)`` for ``N`` envs.

    Constant stiffness (``maps`` is ``None``): the maps of ``kh`` (:func:`zoh_maps`), no level.
    Scheduled: the level nearest to ``kh`` starts, and ``clear`` is the smallest over all
    levels, valid whichever level a later step holds.

    :param kh: the drawn or requested stiffnesses ``(N,)``.
    :param cfg: the env's parameters.
    :param maps: the levels' maps (:func:`level_maps`) or ``None``.
    """
    if maps is None:
        phi, clear, rows = dynamics.zoh_maps(kh, cfg)
        return kh, None, phi, clear, rows
    level = nearest_level(kh, maps.levels)
    kh, phi, rows = maps.at(level)
    clear = np.array(maps.clear)[:, None].repeat(len(level), axis=1)
    return kh, level, phi, clear, rows
