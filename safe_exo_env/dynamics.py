"""The plant of ``SafeExo-v0`` and its constraint check, as pure functions over a batch of envs.

The plant is ``P(s) = kh / (me s² + be s + kh)`` in the observable canonical coordinates of
:func:`shields.plant.canonical_form` (4)-(5): ``x1 = y``, ``x2 = ẏ + (be/me) y``,
``ẋ = A(kh) x + b(kh) u`` with ``A = [[-be/me, 1], [-kh/me, 0]]``, ``b = [0, kh/me]``. The input
is held over each control period (exact ZOH). At reset, :func:`zoh_maps` builds each episode's
maps (``kh`` changes per episode); a step is then :func:`transition` and :func:`violations`,
written with elementwise arithmetic so that they run on arrays ``(N,)`` (a batch of envs) and on
Python floats (one env) alike (lanes, :mod:`shields.lanes`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from shields import lanes
from shields.plant import canonical_form

if TYPE_CHECKING:
    from safe_exo_env.config import ExoConfig

#: Relative resolution of the between-sample constraint check (see :func:`substeps_needed`).
CHECK_TOLERANCE = 1e-4
#: The levels that settle a step without its sub-samples keep clear of the limits by more than
#: rounding can move a sample.
_SAFE = 1.0 - 1e-9


def derivative_bounds(
    me: float, be: float, kh_max: float, u_max: float, y_max: float, ydot_max: float
) -> tuple[float, float]:
    """Bounds on ``|ÿ|`` and ``|y⃛|`` for states in the constraint box and ``|u| <= u_max``.

    From ``me ÿ = kh (u - y) - be ẏ`` and, with ``u`` held over a step, ``me y⃛ = -kh ẏ - be ÿ``.

    :param me: exoskeleton mass.
    :param be: damping.
    :param kh_max: largest stiffness.
    :param u_max: actuator limit.
    :param y_max: contact-force limit.
    :param ydot_max: force-rate limit.
    """
    d2 = kh_max / me * (u_max + y_max) + be / me * ydot_max
    d3 = kh_max / me * ydot_max + be / me * d2
    return d2, d3


def substeps_needed(
    dt: float,
    me: float,
    be: float,
    kh_max: float,
    u_max: float,
    y_max: float,
    ydot_max: float,
    tol: float = CHECK_TOLERANCE,
) -> int:
    """Sub-samples per step so that a peak between sub-samples overshoots by at most ``tol``.

    Between sub-samples ``δ = dt/M`` apart, a smooth ``f`` with ``|f''| <= K`` peaks at most
    ``K δ²/8`` above its larger neighbouring sample (``f' = 0`` at the peak, which lies within
    ``δ/2`` of a sample). Applied to ``y/y_max`` (``K = d2/y_max``) and ``ẏ/ẏ_max``
    (``K = d3/ẏ_max``) with the bounds of :func:`derivative_bounds`. On the paper's plant at
    ``dt = 0.02`` this gives ``M = 10``: ≤ 8.5e-5 on ``|y|``, ≤ 9.2e-5 (relative) on ``|ẏ|``.

    :param dt: control period.
    :param me: exoskeleton mass.
    :param be: damping.
    :param kh_max: largest stiffness.
    :param u_max: actuator limit.
    :param y_max: contact-force limit.
    :param ydot_max: force-rate limit.
    :param tol: the overshoot allowed, relative to the limits.
    """
    d2, d3 = derivative_bounds(me, be, kh_max, u_max, y_max, ydot_max)
    k = max(d2 / y_max, d3 / ydot_max)
    return max(1, math.ceil(dt * math.sqrt(k / (8.0 * tol)) - 1e-9))


def continuous_matrices(kh: np.ndarray, cfg: ExoConfig) -> tuple[np.ndarray, np.ndarray]:
    """``A (N, 2, 2)`` and ``b (N, 2)`` at the true stiffnesses ``kh (N,)``, (4)-(5).

    :param kh: true stiffnesses.
    :param cfg: the env's parameters (``me``, ``be``).
    """
    kh = np.asarray(kh, dtype=float)
    a = np.stack([np.full_like(kh, cfg.be / cfg.me), kh / cfg.me], axis=-1)
    b = np.stack([np.zeros_like(kh), kh / cfg.me], axis=-1)
    A, bu, _ = canonical_form(a, b)
    return A, bu


def expm_batched(X: np.ndarray) -> np.ndarray:
    """Matrix exponential of a stack ``X (..., n, n)`` of small matrices, to double precision.

    Scaling and squaring: ``expm(X) = expm(X / 2^s)^(2^s)`` with ``θ = ‖X‖₁ / 2^s <= 1/2`` and
    the Taylor polynomial of degree 16, whose remainder ``θ^17/17! · e^θ`` is below 1e-18 for
    every ``θ <= 1/2``. The degree is the same for every matrix, so a matrix's exponential does
    not depend on the others in the stack (one env's maps are the same alone or in a batch).
    Plain batched numpy: ``scipy.linalg.expm`` goes through threaded OpenBLAS calls that take
    milliseconds per 3x3 matrix when other processes compete for the cores.

    :param X: the matrices, ``(..., n, n)``.
    """
    X = np.asarray(X, dtype=float)
    n = X.shape[-1]
    norm = np.abs(X).sum(axis=-2).max(axis=-1)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5))).astype(int)
    Xs = X / np.ldexp(1.0, s)[..., None, None]
    degree = 16
    eye = np.eye(n)
    E = np.broadcast_to(eye, X.shape).copy()
    for k in range(degree, 0, -1):
        E = eye + (Xs @ E) / k
    for i in range(int(s.max(initial=0))):
        sq = s > i
        E[sq] = E[sq] @ E[sq]
    return E


def step_matrices(kh: np.ndarray, cfg: ExoConfig) -> np.ndarray:
    """Stacked sub-sample maps ``G (N, 2(M + 1) + 2, 3)`` acting on ``z = [x1, x2, u]``.

    Exact ZOH: ``[x(τ); u] = expm([[A, b], [0, 0]] τ) [x; u]`` at ``τ_m = m dt/M``, m = 0..M
    (both ends of the step, so a violation that lasts past a sample counts in both steps).
    Rows ``0:M+1`` give ``y(τ_m)/y_max``, the next ``M+1`` give ``ẏ(τ_m)/ẏ_max`` (a violation
    in the step is ``max |rows z| > 1`` over either block); the last two rows are ``x(dt)``.

    :param kh: true stiffnesses ``(N,)``.
    :param cfg: the env's parameters.
    """
    A, bu = continuous_matrices(kh, cfg)
    n, m = A.shape[0], cfg.substeps
    aug = np.zeros((n, 3, 3))
    aug[:, :2, :2] = A
    aug[:, :2, 2] = bu
    # [x; u] evolves autonomously under the augmented matrix, so E(τ_m) = E(δ)^m exactly; the
    # powers cost M tiny products instead of M exponentials.
    step = expm_batched(aug * (cfg.dt / m))
    E = np.empty((n, m + 1, 3, 3))
    E[:, 0] = np.eye(3)
    for j in range(1, m + 1):
        E[:, j] = E[:, j - 1] @ step
    E = E[:, :, :2, :]  # (N, M + 1, 2, 3)
    rows_y = E[:, :, 0, :] / cfg.y_max
    rows_d = (E[:, :, 1, :] - (cfg.be / cfg.me) * E[:, :, 0, :]) / cfg.ydot_max
    return np.concatenate([rows_y, rows_d, E[:, -1]], axis=1)


def interpolation_residuals(G: np.ndarray, cfg: ExoConfig) -> np.ndarray:
    """Per-coordinate bounds ``R (N, 2, 3)`` for a rigorous no-violation test of one step.

    With ``g_0`` the output row at ``τ = 0`` and ``g_M`` at ``τ = dt``, each sub-sample row is
    ``g_m = (1 - s_m) g_0 + s_m g_M + r_m`` (``s_m = m/M``, m = 0..M), so for any ``z``
    ``max_m |g_m z| <= max(|g_0 z|, |g_M z|) + Σ_j R_j |z_j|`` with ``R_j = max_m |r_mj|``.
    When that bound is below 1 the full sub-sample check cannot find a violation, which lets the
    check be skipped on most steps. Index 0 is ``y/y_max``, index 1 ``ẏ/ẏ_max``.

    :param G: the maps of :func:`step_matrices`.
    :param cfg: the env's parameters (``substeps``).
    """
    m = cfg.substeps
    s = (np.arange(0, m + 1) / m)[None, :, None]
    out = np.empty((G.shape[0], 2, 3))
    for i, start in enumerate((0, m + 1)):
        rows = G[:, start : start + m + 1]
        r = rows - (1.0 - s) * rows[:, :1] - s * rows[:, -1:]
        out[:, i] = np.abs(r).max(axis=1)
    return out


def zoh_maps(kh: np.ndarray, cfg: ExoConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The per-episode maps of envs with true stiffnesses ``kh (N,)``: ``(phi, clear, rows)``.

    ``phi (6, N)``: the exact one-step map, ``x1' = phi0 x1 + phi1 x2 + phi2 u`` and
    ``x2' = phi3 x1 + phi4 x2 + phi5 u``. ``rows (3, 2(M + 1), N)``: the sub-sample rows of
    ``y/y_max`` then ``ẏ/ẏ_max`` (:func:`step_matrices`), by input coordinate.
    ``clear (2, N)``: the levels of ``|y|`` and ``|ẏ|`` at both ends of a step below which no
    sub-sample can break a limit.

    ``clear`` is the interpolation bound of :func:`interpolation_residuals` made constant: a
    step whose two ends have ``|y| < clear_0 <= y_max`` and ``|ẏ| < clear_1 <= ẏ_max`` starts
    in the box ``|x1| <= y_max``, ``|x2| <= ẏ_max + (be/me) y_max``, with ``|u| <= ū``, where
    the residual term is at most ``ρ = R · (y_max, ẏ_max + (be/me) y_max, ū)``; so
    ``clear = (1 - ρ) · limit`` (less a rounding margin). A step that does not start in the box
    has an end above ``clear`` and is checked at every sub-sample. Coefficients come first so
    that one env's are Python floats after ``tolist()``.

    :param kh: true stiffnesses, one per env.
    :param cfg: the env's parameters.
    """
    G = step_matrices(np.asarray(kh, dtype=float), cfg)
    n_con = 2 * (cfg.substeps + 1)
    phi = G[:, n_con:].reshape(-1, 6).T.copy()
    box = np.array([cfg.y_max, cfg.ydot_max + cfg.be / cfg.me * cfg.y_max, cfg.u_max])
    rho = interpolation_residuals(G, cfg) @ box  # (N, 2), relative to the limits
    limits = np.array([cfg.y_max, cfg.ydot_max])
    clear = ((_SAFE - rho) * limits).T.copy()
    return phi, clear, np.ascontiguousarray(G[:, :n_con].transpose(2, 1, 0))


def transition(phi: Any, x1: Any, x2: Any, u: Any) -> tuple[Any, Any]:
    """The exact ZOH step ``x(t + dt)`` from ``x(t) = (x1, x2)`` under the held input ``u``.

    :param phi: the six coefficients of :func:`zoh_maps` (arrays ``(N,)`` or floats).
    :param x1: ``y`` now.
    :param x2: ``ẏ + (be/me) y`` now.
    :param u: the actuator force held over the step.
    """
    p0, p1, p2, p3, p4, p5 = phi
    return p0 * x1 + p1 * x2 + p2 * u, p3 * x1 + p4 * x2 + p5 * u


def subsample_peaks(rows: np.ndarray, x1: Any, x2: Any, u: Any) -> tuple[Any, Any]:
    """``max_m |y(τ_m)|/y_max`` and ``max_m |ẏ(τ_m)|/ẏ_max`` over the sub-samples of a step.

    :param rows: the sub-sample rows of :func:`zoh_maps`, ``(3, R, N)`` or one env's ``(3, R)``.
    :param x1: ``y`` at the start of the step.
    :param x2: ``ẏ + (be/me) y`` at the start of the step.
    :param u: the held input.
    """
    v = np.abs(np.einsum("kr...,k...->r...", rows, np.array([x1, x2, u])))
    m = len(v) // 2
    return np.maximum.reduce(v[:m]), np.maximum.reduce(v[m:])


def magnitudes(x1: Any, x2: Any, cfg: ExoConfig) -> tuple[Any, Any]:
    """``(|y|, |ẏ|)`` of the canonical state ``(x1, x2)``, with ``ẏ = x2 - (be/me) x1``.

    :param x1: ``y``.
    :param x2: ``ẏ + (be/me) y``.
    :param cfg: the env's parameters (``be/me``).
    """
    return abs(x1), abs(x2 - cfg.be / cfg.me * x1)


def violations(
    clear: tuple[float, float],
    rows: np.ndarray,
    x1: Any,
    x2: Any,
    u: Any,
    n1: Any,
    n2: Any,
    start_near: bool,
    cfg: ExoConfig,
) -> tuple[Any, Any, bool]:
    """Whether the step from ``(x1, x2)`` to ``(n1, n2)`` breaks ``|y| <= y_max`` (force) or
    ``|ẏ| <= ẏ_max`` (force rate) at any of its ``M + 1`` sub-samples (28).

    Most steps are settled by their two ends: when ``|y|`` and ``|ẏ|`` (:func:`magnitudes`) are
    below the levels ``clear`` of :func:`zoh_maps` at both, no sub-sample can break a limit. The
    start of a step is the end of the one before, so each sample is measured once: ``start_near``
    is the previous step's ``end_near`` (``True`` after a reset). Otherwise every sub-sample is
    computed (:func:`subsample_peaks`). The result is the same either way.

    :param clear: the levels of :func:`zoh_maps`; for a batch, the smallest over its envs.
    :param rows: the sub-sample rows of :func:`zoh_maps`.
    :param x1: ``y`` at the start of the step.
    :param x2: ``ẏ + (be/me) y`` at the start of the step.
    :param u: the held input.
    :param n1: ``y`` at the end of the step (:func:`transition`).
    :param n2: ``x2`` at the end of the step.
    :param start_near: whether some env may have been at a level at the start of the step.
    :param cfg: the env's parameters (``be/me``).
    :return: ``force``, ``rate`` (per env) and ``end_near``, for the next step.
    """
    y_end, d_end = magnitudes(n1, n2, cfg)
    end_near = bool(lanes.largest(y_end) >= clear[0] or lanes.largest(d_end) >= clear[1])
    if not (start_near or end_near):
        no = lanes.falses(n1)
        return no, no, False
    py, pd = subsample_peaks(rows, x1, x2, u)
    return lanes.as_flag(py > 1.0), lanes.as_flag(pd > 1.0), end_near
