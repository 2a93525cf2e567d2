"""The one step and the one reset of ``SafeExo-v0``, over an explicit state.

Modelled on Gymnasium's functional envs (``gymnasium.experimental.functional.FuncEnv`` run by
``gymnasium.envs.functional_jax_env``, e.g. ``gymnasium/envs/phys2d/pendulum.py``): the state
is a value (:class:`ExoState`); :func:`initial` makes it, :func:`transition` moves it by one
control period, :func:`outcome` reads the step's termination and ``info`` off it, and
:func:`step` is the two in a row. The Gymnasium classes only hold the state and do the
autoreset: :class:`~safe_exo_env.env.SafeExoEnv` holds one env's state as Python floats and
:class:`~safe_exo_env.vector.SafeExoVectorEnv` a batch's as arrays with a leading env axis,
putting new episodes into finished sub-envs with :func:`restart`. The same code runs on both
through lanes (:mod:`shields.lanes`); the task's pieces are in :mod:`safe_exo_env.task`, the
plant's step in :mod:`safe_exo_env.dynamics`.

Two buffers of the state are written in place, for speed: the observation (the shells hand out
copies) and a batch's reference table (never handed out). Every other value is new after a step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from safe_exo_env import dynamics, schedules, task
from safe_exo_env.config import ExoConfig, check_max_episode_steps
from safe_exo_env.schedules import LevelMaps
from shields import lanes

Lane = Any  # a Python float (one env) or an array (N,) (a batch), see shields.lanes


@dataclass(frozen=True)
class EnvParams:
    """What a step needs beside the state, fixed when the env is made.

    :param cfg: the env's parameters.
    :param limit: the truncation inside the env (``max_episode_steps``; ``None``: none).
    """

    cfg: ExoConfig
    limit: int | None = None
    #: The exact maps of every level of ``cfg.kh_schedule``, built once (``None`` without one).
    maps: LevelMaps | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "limit", check_max_episode_steps(self.limit))
        sched = self.cfg.kh_schedule
        object.__setattr__(self, "maps", None if sched is None else schedules.level_maps(self.cfg))


class ExoState(NamedTuple):
    """The state of one env (Python floats, ``list`` table) or of a batch (arrays ``(N,)``)."""

    x1: Lane  #: the true ``y``
    x2: Lane  #: the true ``ẏ + (be/me) y``
    u: Lane  #: the input held over the last step
    steps: Lane  #: steps taken in the episode (int)
    clock: int  #: steps since the batch started together: no episode is longer
    near: bool  #: whether some env may be near a limit (the step's start is checked)
    episode_cost: Lane
    violating_steps: Lane
    kh: Lane  #: the true stiffness over the last step
    phi: tuple[Lane, ...]  #: the six coefficients of the one-step map
    clears: tuple[Lane, Lane]  #: each env's levels of :func:`dynamics.zoh_maps`
    clear: tuple[float, float]  #: the lowest of ``clears``, for the whole batch
    rows: np.ndarray  #: the sub-sample rows of :func:`dynamics.zoh_maps`
    level: np.ndarray  #: the schedule's level index (zeros without a schedule)
    target: np.ndarray  #: the rate-limited schedule's target level
    key: np.ndarray  #: the episode's schedule key
    ref: Lane  #: ``ref / y_max`` now
    table: Any  #: the reference rows (:func:`task.reference_rows`), a list for one env
    signals: list[Any]  #: the reference signals
    obs: np.ndarray  #: the observation now (written in place)
    synced: bool  #: every episode of the batch at the same step


#: What happened during a step, per env: ``(cost, force, rate, saturated)``, the cost and the
#: constraints broken (a plain tuple: a named one costs a microsecond per step to build).
Events = tuple[Lane, Lane, Lane, Lane]


def _lanes(kh: np.ndarray, phi: np.ndarray, rows: np.ndarray, one: bool) -> tuple:
    """``(kh, phi, rows)`` as lanes: one env's as Python floats, a batch's as arrays."""
    if one:
        return float(kh[0]), tuple(phi[:, 0].tolist()), rows[:, :, 0]
    return kh, tuple(phi), rows


def initial(
    rngs: Sequence[np.random.Generator],
    params: EnvParams,
    kh: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    width: int = task.TABLE_STEPS + 1,
    *,
    one: bool = False,
) -> ExoState:
    """New episodes, one per random generator (:func:`task.draw_episodes`).

    :param rngs: the envs' generators.
    :param params: the env's parameters.
    :param kh: stiffnesses from ``reset(options=...)`` ``(N,)``, or ``None``.
    :param x0: true initial states ``(N, 2)``, or ``None`` (at rest).
    :param width: reference-table rows to build now (later steps extend it).
    :param one: one env: the state's lanes are Python floats.
    :return: the state at ``t = 0``.
    """
    cfg = params.cfg
    kh, signals, key = task.draw_episodes(rngs, cfg, kh)
    kh, level, phi, clear, rows = schedules.episode_maps(kh, cfg, params.maps)
    n = len(rngs)
    if level is None:
        level = np.zeros(n, dtype=np.int64)
    table = task.reference_rows(signals, cfg, 0, width)
    x = np.zeros((n, 2)) if x0 is None else np.asarray(x0, dtype=float)
    kh, phi, rows = _lanes(kh, phi, rows, one)
    if one:
        table = table[0].tolist()
        (x1, x2), row = x[0].tolist(), table[0]
        clears = clear_min = tuple(clear[:, 0].tolist())
        zero, count, ref = 0.0, 0, row[0]
    else:
        x1, x2, row = x[:, 0].copy(), x[:, 1].copy(), table[:, 0]
        clears = (clear[0].copy(), clear[1].copy())
        clear_min = (float(clear[0].min()), float(clear[1].min()))
        zero, count, ref = np.zeros(n), np.zeros(n, dtype=np.int64), row[:, 0].copy()
    obs = task.initial_observation(x1, row, cfg)
    return ExoState(
        x1, x2, zero, count, 0, True, zero, count, kh, phi, clears, clear_min, rows,
        level, level, key, ref, table, signals, obs, True,
    )  # fmt: skip


def restart(state: ExoState, idx: np.ndarray, fresh: ExoState) -> ExoState:
    """A batch's state with sub-envs ``idx`` replaced by the new episodes ``fresh``.

    :param state: the batch's state.
    :param idx: the sub-envs to restart (sorted, distinct).
    :param fresh: ``len(idx)`` new episodes (:func:`initial`).
    :return: the new state (the others' values unchanged).
    """
    if len(idx) == len(state.x1):
        return fresh._replace(obs=fresh.obs.copy())  # fresh's buffer may start over again

    def put(mine: np.ndarray, new: Any) -> np.ndarray:
        out = mine.copy()  # arrays handed out in an earlier info are never written
        out[idx] = new
        return out

    state.table[idx, : fresh.table.shape[1]] = fresh.table
    state.obs[idx] = fresh.obs
    signals = list(state.signals)
    for i, sig in zip(idx.tolist(), fresh.signals, strict=True):
        signals[i] = sig
    rows = state.rows.copy()
    rows[:, :, idx] = fresh.rows
    clears = (put(state.clears[0], fresh.clears[0]), put(state.clears[1], fresh.clears[1]))
    return state._replace(
        x1=put(state.x1, fresh.x1),
        x2=put(state.x2, fresh.x2),
        u=put(state.u, fresh.u),
        steps=put(state.steps, fresh.steps),
        near=True,  # the new states are measured by the next step
        episode_cost=put(state.episode_cost, fresh.episode_cost),
        violating_steps=put(state.violating_steps, fresh.violating_steps),
        kh=put(state.kh, fresh.kh),
        phi=tuple(put(p, q) for p, q in zip(state.phi, fresh.phi, strict=True)),
        clears=clears,
        clear=(float(clears[0].min()), float(clears[1].min())),
        rows=rows,
        level=put(state.level, fresh.level),
        target=put(state.target, fresh.target),
        key=put(state.key, fresh.key),
        ref=put(state.ref, fresh.ref),
        signals=signals,
        synced=False,
    )


def _scheduled(state: ExoState, maps: LevelMaps, cfg: ExoConfig) -> tuple:
    """``(kh, phi, rows, level, target)`` of the coming step under ``cfg.kh_schedule``
    (:func:`schedules.advance`); the maps are gathered only when some level changes."""
    level, target = schedules.advance(
        cfg.kh_schedule,  # type: ignore[arg-type]
        state.key,
        np.atleast_1d(state.steps),  # uint64 arrays wrap silently, numpy scalars warn
        state.level,
        state.target,
        len(maps.levels),
    )
    if lanes.anywhere(level != state.level):
        kh, phi, rows = _lanes(*maps.at(level), one=state.x1.__class__ is float)
        return kh, phi, rows, level, target
    return state.kh, state.phi, state.rows, level, target


def _reference_row(state: ExoState, steps: Lane, clock: int, cfg: ExoConfig) -> tuple:
    """``(table, row)``: the table, extended (doubled) when an episode reaches its end, and the
    row of ``ref / y_max`` at each env's step."""
    table = state.table
    one = table.__class__ is list
    width = len(table) if one else table.shape[1]
    if clock >= width and (one or steps.max() >= width):
        ext = task.reference_rows(state.signals, cfg, width, 2 * width)
        table = table + ext[0].tolist() if one else np.concatenate([table, ext], axis=1)
    if one:
        return table, table[steps]
    if state.synced:  # a view, not a gather
        return table, table[:, int(steps[0])]
    return table, table[np.arange(len(steps)), steps]


def transition(state: ExoState, a: Lane, params: EnvParams) -> tuple[ExoState, Lane, Events]:
    """Hold ``u = ū clip(a, -1, 1)`` over ``dt`` (exact ZOH) and check (28)-(29) on the way.

    :param state: the state now.
    :param a: the actions.
    :param params: the env's parameters.
    :return: the state after the step, the reward and the step's :data:`Events`.
    :raises InvalidActionError: on a non-finite action (:func:`task.saturate`).
    """
    cfg = params.cfg
    if params.maps is None:
        kh, phi, rows, level, target = state.kh, state.phi, state.rows, state.level, state.target
    else:
        kh, phi, rows, level, target = _scheduled(state, params.maps, cfg)
    a, saturated = task.saturate(a)
    u = cfg.u_max * a
    x1, x2 = state.x1, state.x2
    n1, n2 = dynamics.transition(phi, x1, x2, u)
    force, rate, near = dynamics.violations(state.clear, rows, x1, x2, u, n1, n2, state.near, cfg)
    steps, clock = state.steps + 1, state.clock + 1
    table, row = _reference_row(state, steps, clock, cfg)
    ref = row[0] if table.__class__ is list else row[:, 0]
    task.observe(state.obs, n1, a, row, cfg)
    c = task.cost(force, rate, saturated)
    episode_cost, violating = task.tally(state.episode_cost, state.violating_steps, c)
    new = ExoState(
        n1, n2, u, steps, clock, near, episode_cost, violating, kh, phi, state.clears,
        state.clear, rows, level, target, state.key, ref, table, state.signals, state.obs,
        state.synced,
    )  # fmt: skip
    return new, task.reward(n1, ref, a, cfg), (c, force, rate, saturated)


def outcome(state: ExoState, events: Events, params: EnvParams) -> tuple[Lane, Lane, dict]:
    """The step's ``terminated``, ``truncated`` and ``info``, from the state after it.

    :param state: the state after the step.
    :param events: the step's events.
    :param params: the env's parameters.
    """
    c, force, rate, saturated = events
    cfg = params.cfg
    info = task.step_info(
        c, force, rate, saturated, state.episode_cost, state.violating_steps,
        state.x1, state.x2, state.ref, state.kh, cfg,
    )  # fmt: skip
    return task.terminal(c, cfg), task.truncated(state.steps, params.limit), info


def step(state: ExoState, a: Lane, params: EnvParams) -> tuple[ExoState, Lane, Lane, Lane, dict]:
    """One env step: :func:`transition` then :func:`outcome`.

    :param state: the state now.
    :param a: the actions.
    :param params: the env's parameters.
    :return: the new state, reward, terminated, truncated and info.
    """
    state, r, events = transition(state, a, params)
    terminated, truncated, info = outcome(state, events, params)
    return state, r, terminated, truncated, info


def masked(events: Events, keep: np.ndarray) -> Events:
    """The events of a batch with the sub-envs outside ``keep`` cleared (an ignored step).

    :param events: the step's events.
    :param keep: the sub-envs whose step counts.
    """
    _, force, rate, saturated = events
    force, rate, saturated = force & keep, rate & keep, saturated & keep
    return task.cost(force, rate, saturated), force, rate, saturated


def reset_info(state: ExoState, params: EnvParams) -> dict[str, Any]:
    """The ``info`` of a reset (:func:`task.reset_info`).

    :param state: the state at the start of the episodes.
    :param params: the env's parameters.
    """
    return task.reset_info(state.x1, state.x2, state.ref, state.kh, params.cfg)
