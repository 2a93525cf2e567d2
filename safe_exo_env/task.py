"""The pieces of the ``SafeExo-v0`` task as pure functions: episode draws, reference table,
action check, observation, reward, cost, termination and ``info``.

They are composed into the one env step and reset by :mod:`safe_exo_env.functional`. Each runs
on lanes (:mod:`shields.lanes`): Python floats for one env, arrays with a leading env axis for a
batch; the plant's own step is in :mod:`safe_exo_env.dynamics`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from safe_exo_env.config import ExoConfig
from safe_exo_env.errors import InvalidActionError
from safe_exo_env.references import evaluate_grid, sample_many
from shields import lanes

#: Squared normalised tracking error is clipped here so that the reward is bounded.
ERROR_CLIP = 4.0
#: Reference-table rows built at reset at most (20 s at 50 Hz); longer episodes extend it.
TABLE_STEPS = 1000


# -- episodes ------------------------------------------------------------------------------------
def draw_episodes(
    rngs: Sequence[np.random.Generator], cfg: ExoConfig, kh: np.ndarray | None = None
) -> tuple[np.ndarray, list[Any], np.ndarray]:
    """The true stiffness, the reference signal and the schedule key of a new episode per
    random generator.

    Each generator draws ``kh`` first (always, then overridden by ``kh`` or ``cfg.kh``, so that
    the reference does not depend on the options), then its reference signal, then, with a
    ``kh_schedule`` only, the key of the episode's schedule (:mod:`safe_exo_env.schedules`).

    :param rngs: one random generator per env.
    :param cfg: the env's parameters.
    :param kh: stiffnesses from ``reset(options=...)``, one per generator, or ``None``.
    :return: ``kh (N,)`` (the start of a schedule), the ``N`` signals and the keys
        ``uint64 (N,)`` (zeros without a schedule).
    """
    drawn = np.array([float(rng.uniform(*cfg.kh_range)) for rng in rngs])
    if kh is None:
        kh = drawn if cfg.kh is None else np.full(len(rngs), cfg.kh)
    signals = sample_many(cfg.generator, rngs)
    keys = np.zeros(len(rngs), dtype=np.uint64)
    if cfg.kh_schedule is not None:
        keys = np.array([rng.integers(0, 2**63) for rng in rngs], dtype=np.uint64)
    return np.asarray(kh, dtype=float), signals, keys


def reference_rows(
    signals: Sequence[Any], cfg: ExoConfig, k0: int, k1: int, out: np.ndarray | None = None
) -> np.ndarray:
    """``rows[i, k - k0] = [ref_i(t_k), ref_i(t_k + d_1), ...] / y_max`` for ``k0 <= k < k1``.

    ``t_k = k dt``; the whole episode's table is built at reset so a step only indexes it.
    Batched over the signals (one per env), shape ``(len(signals), k1 - k0, 1 + P)``.

    :param signals: one reference signal per env.
    :param cfg: the env's parameters (``dt``, preview, ``y_max``).
    :param k0: first step.
    :param k1: end step (exclusive).
    :param out: written in place when given (no temporary of that size).
    """
    offs = (0, *cfg.preview_steps)
    n = k1 - k0
    r = evaluate_grid(signals, k0, n + max(offs), cfg.dt)
    r *= 1.0 / cfg.y_max
    if out is None:
        out = np.empty((len(signals), n, len(offs)))
    for j, off in enumerate(offs):
        out[:, :, j] = r[:, off : off + n]
    return out


# -- actions -------------------------------------------------------------------------------------
def check_finite(a: Any) -> None:
    """Reject non-finite actions before they reach the state.

    :param a: the actions (an array ``(N,)`` or a float).
    :raises InvalidActionError: naming the values (and, in a batch, the sub-envs).
    """
    if lanes.all_finite(a):
        return
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0:
        raise InvalidActionError(f"action must be finite, got {a!r}; the state was not changed")
    bad = np.flatnonzero(~np.isfinite(arr)).tolist()
    raise InvalidActionError(
        f"actions must be finite, got {arr[bad].tolist()} at sub-envs {bad}; no state was changed"
    )


def saturate(a: Any) -> tuple[Any, Any]:
    """The applied action ``clip(a, -1, 1)`` (the actuator cannot exceed ``ū``) and whether it
    was clipped (an ``actuator`` violation, (29)).

    :param a: the actions.
    :raises InvalidActionError: on a non-finite action (:func:`check_finite`).
    """
    if lanes.largest(abs(a)) <= 1.0:  # the common case; NaN fails the test
        return a, lanes.falses(a)
    check_finite(a)
    return lanes.clip(a, -1.0, 1.0), abs(a) > 1.0


# -- observation, reward, cost -------------------------------------------------------------------
def observe(out: np.ndarray, y: Any, a: Any, ref_row: Any, cfg: ExoConfig) -> None:
    """Write the observation after a step into ``out``, which holds the one before it.

    Layout ``[y/y_max, a, ref(t), ref(t + d_p)..., y/y_max j = 1..H steps ago,
    a j = 1..H steps ago]`` (:class:`~safe_exo_env.env.SafeExoEnv`): the history shifts by one.

    :param out: float32 observations, ``(N, D)`` or one env's ``(D,)``; updated in place.
    :param y: the contact force now (unclipped).
    :param a: the applied action of the step.
    :param ref_row: ``ref / y_max`` now and at the preview times (:func:`reference_rows`).
    :param cfg: the env's parameters.
    """
    h = cfg.history
    if h:
        s = 3 + len(cfg.preview_steps)
        out[..., s + 1 : s + h] = out[..., s : s + h - 1]
        out[..., s + h + 1 : s + 2 * h] = out[..., s + h : s + 2 * h - 1]
        out[..., s] = out[..., 0]
        out[..., s + h] = out[..., 1]
    bound = cfg.obs_y_bound
    out[..., 0] = lanes.clip(y / cfg.y_max, -bound, bound)
    out[..., 1] = a
    out[..., 2 : 3 + len(cfg.preview_steps)] = ref_row


def initial_observation(y: Any, ref_row: Any, cfg: ExoConfig) -> np.ndarray:
    """The observation at reset: no action applied yet (0) and an empty history (0).

    :param y: the initial contact force.
    :param ref_row: the reference row at ``t = 0``.
    :param cfg: the env's parameters.
    """
    out = np.zeros((*np.shape(y), cfg.obs_dim), dtype=np.float32)
    observe(out, y, 0.0, ref_row, cfg)
    return out


def reward(y: Any, ref: Any, a: Any, cfg: ExoConfig) -> Any:
    """``r = -min(e², 4) - λ a²`` with ``e = y/y_max - ref/y_max`` at the end of the step.

    :param y: the contact force at the end of the step.
    :param ref: ``ref / y_max`` at the end of the step.
    :param a: the applied (saturated) action.
    :param cfg: the env's parameters (``y_max``, ``λ = action_penalty``).
    """
    e = y / cfg.y_max - ref
    return -cfg.action_penalty * (a * a) - lanes.minimum(e * e, ERROR_CLIP)


def cost(force: Any, rate: Any, saturated: Any) -> Any:
    """The number of constraints violated during the step: 0, 1, 2 or 3 (as a float).

    :param force: ``|y| > y_max`` at some sub-sample.
    :param rate: ``|ẏ| > ẏ_max`` at some sub-sample.
    :param saturated: the action was clipped.
    """
    return (force + 0.0) + rate + saturated


def tally(episode_cost: Any, violating_steps: Any, c: Any) -> tuple[Any, Any]:
    """The episode's running totals after a step: cost, and steps with a cost.

    New values (arrays handed out in an earlier info are never written); the same ones when no
    env has a cost, the common case.

    :param episode_cost: the total before the step.
    :param violating_steps: the count before the step.
    :param c: the step's cost.
    """
    if not lanes.anywhere(c > 0.0):  # costs are >= 0
        return episode_cost, violating_steps
    return episode_cost + c, violating_steps + (c > 0.0)


def terminal(c: Any, cfg: ExoConfig) -> Any:
    """End of the episode: at the first violating step when ``terminate_on_violation``.

    :param c: the step's cost.
    :param cfg: the env's parameters.
    """
    return c > 0.0 if cfg.terminate_on_violation else lanes.falses(c)


def truncated(steps: Any, limit: int | None) -> Any:
    """The time limit: ``steps >= limit`` (never when ``limit`` is ``None``).

    :param steps: steps taken in the episode.
    :param limit: the episode's step limit.
    """
    return steps >= limit if limit is not None else steps < 0


# -- info ----------------------------------------------------------------------------------------
def step_info(
    c: Any,
    force: Any,
    rate: Any,
    saturated: Any,
    episode_cost: Any,
    episode_violating_steps: Any,
    x1: Any,
    x2: Any,
    ref: Any,
    kh: Any,
    cfg: ExoConfig,
) -> dict[str, Any]:
    """The ``info`` dict of a step or a reset (its keys are documented on ``SafeExoEnv``).

    :param c: the step's cost.
    :param force: force-limit violation.
    :param rate: force-rate violation.
    :param saturated: actuator violation.
    :param episode_cost: running total of the cost.
    :param episode_violating_steps: running count of steps with a cost.
    :param x1: the true ``x1 = y`` now.
    :param x2: the true ``x2`` now.
    :param ref: ``ref / y_max`` now.
    :param kh: the true stiffness.
    :param cfg: the env's parameters.
    """
    ref = ref * cfg.y_max
    return {
        "cost": c,
        "violations": {"force": force, "force_rate": rate, "actuator": saturated},
        "episode_cost": episode_cost,
        "episode_violating_steps": episode_violating_steps,
        "y": x1,
        "ref": ref,
        "tracking_error": x1 - ref,
        "privileged": {"x": lanes.stacked(x1, x2), "kh": kh},
    }


def reset_info(x1: Any, x2: Any, ref: Any, kh: Any, cfg: ExoConfig) -> dict[str, Any]:
    """The ``info`` dict at reset: no step taken, so no cost yet.

    :param x1: the true initial ``x1 = y``.
    :param x2: the true initial ``x2``.
    :param ref: ``ref / y_max`` at ``t = 0``.
    :param kh: the true stiffness.
    :param cfg: the env's parameters.
    """
    no, zero = lanes.falses(x1), lanes.zeros(x1)
    return step_info(zero, no, no, no, zero, lanes.int_zeros(x1), x1, x2, ref, kh, cfg)
