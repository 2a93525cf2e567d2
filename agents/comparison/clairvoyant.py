"""The clairvoyant optimum of a ``SafeExo-v0`` episode: an upper bound on the return of every safe
policy (it knows the true stiffness and the whole future reference; no causal policy reaches it).

An oracle for evaluation, not a controller: it reads the episode's true stiffness ``kh``
(``info["privileged"]``), its start and its whole future reference, and solves one convex
programme over the episode's actions (cvxpy, Clarabel):

    maximise    Σ_{k=1..N} r_k,   r_k = -min(e_k², c²) - λ a_{k-1}²,   e_k = y_k / y_max - ref_k
    subject to  x_{k+1} = Ad x_k + bd ū a_k           (exact ZOH of (4)-(5) at the true kh)
                |a_k| <= 1                             (29)
                |y(τ)| <= y_max, |ẏ(τ)| <= ẏ_max        (28) at the env's M + 1 sub-samples of
                                                       every step (linear in x_k, a_k)
                ‖x_k‖_c <= 1, k = 0..N                 (``certified``: inside Ω_c, (21))

with ``c² = ERROR_CLIP`` and ``λ`` the env's ``action_penalty`` (the reward of
:class:`safe_exo_env.env.SafeExoEnv`). The composite norm is second-order-cone representable
(its unit ball is the convex hull of the ellipsoids, Hu & Lin 2003): ``x = Σ_j z_j``,
``‖L_j⁻¹ z_j‖ <= t_j``, ``Σ_j t_j <= 1`` with ``Q_j = L_j L_jᵀ`` (15), (19)-(21).

**The reward is not concave**: the clip makes ``-min(e², c²)`` convex beyond ``|e| = c``. The
programme maximises instead, per step, the concave envelope of the reward over the errors that
step can reach (``|y_k| <= min(y_max, reach_k)``, ``reach_k`` the largest ``|y_k|`` any
``|u| <= ū`` gives from the start): ``-e²`` where the clip cannot be reached, else ``-e²``
continued by its tangent through the clip's far corner ``(e_hi, -c²)``. This envelope is ``>=``
the reward on every reachable error, so the optimum is an upper bound on the return of every
policy satisfying the constraints; it equals the reward wherever the solution stays off the
tangent pieces, and then the bound is attained (``exact``); it is so in every episode
measured (the evaluation seeds; the paper's and the steps reference). Every solution is
replayed through the real env (``env.step(a)``): it must give the programme's value and cost
0, else :class:`ClairvoyantError`.

The state constraints are imposed with a relative margin :data:`MARGIN` so that solver
tolerance cannot turn an optimum on the boundary into a counted violation; the figure is
thereby lower than the exact optimum by about that fraction of the constraints' multipliers.

This module builds and solves the programme; reading an episode from the env, its exact ZOH
maps and the replay are :mod:`agents.comparison.clairvoyant_episode` (re-exported here).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse

from agents.comparison.clairvoyant_episode import (
    ENV_ID,
    MAX_STEPS,
    EpisodeData,
    make_env,
    read_episode,
    replay,
    zoh_maps,
)
from agents.errors import AgentInputError, ClairvoyantError

__all__ = [
    "ENV_ID",
    "MARGIN",
    "MAX_STEPS",
    "REPLAY_TOL",
    "ClairvoyantSolution",
    "EpisodeData",
    "clairvoyant_returns",
    "read_episode",
    "replay",
    "solve_episode",
    "solve_episodes",
    "tangent_point",
    "zoh_maps",
]

#: Constraints are tightened to ``1 - MARGIN`` (normalised) so that the replay counts no cost.
MARGIN = 1e-6
#: The replayed return must match the programme's value to this (absolute) tolerance.
REPLAY_TOL = 1e-5
#: Slack (of the envelope's tangent pieces) above this marks a solution as not exact.
_SLACK_TOL = 1e-7


@dataclass(frozen=True)
class ClairvoyantSolution:
    """One solved episode.

    :param seed: the env seed.
    :param certified: whether the state was kept inside ``Ω_c``.
    :param value: the programme's optimum: an upper bound on the return of any policy
        satisfying the same constraints, attained by ``actions`` when ``exact``.
    :param actions: the optimal actions ``a_k`` in ``[-1, 1]``, shape ``(N,)``.
    :param states: the predicted states ``x_0 .. x_N``, shape ``(N + 1, 2)``.
    :param exact: the envelope equals the reward along the solution (see the module notes).
    :param solve_seconds: the wall time of building and solving the programme.
    :param replay_return: the return of ``actions`` replayed in the env (None: not replayed).
    """

    seed: int
    certified: bool
    value: float
    actions: np.ndarray
    states: np.ndarray
    exact: bool
    solve_seconds: float
    replay_return: float | None = None


def _reach(ep: EpisodeData, Ad: np.ndarray, bd: np.ndarray) -> np.ndarray:
    """``reach_k >= |y_k| / y_max`` for every input sequence ``|u| <= ū``, k = 1..N."""
    n = ep.horizon
    free = np.empty(n)
    gain = np.empty(n)
    x, h = ep.x0.copy(), bd.copy()
    for k in range(n):  # free response C Ad^{k+1} x0 and impulse response C Ad^k bd
        x = Ad @ x
        free[k], gain[k] = x[0], h[0]
        h = Ad @ h
    return (np.abs(free) + ep.u_max * np.cumsum(np.abs(gain))) / ep.y_max


def _envelope(
    ep: EpisodeData, Ad: np.ndarray, bd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps where the clip is reachable above / below, and their tangent points ``e0 > 0``.

    On ``e ∈ [lo, hi]`` with ``hi > c`` the concave envelope of ``-min(e², c²)`` is ``-e²`` up
    to ``e0`` (:func:`tangent_point`) and then the tangent through ``(hi, -c²)``; below ``-c``,
    the mirror image. (``hi - lo = 2 min(1, reach) <= 2``, so with the env's ``c = 2`` at most
    one side is ever needed; both are handled.)
    """
    c = math.sqrt(ep.error_clip)
    y_bound = np.minimum(1.0, _reach(ep, Ad, bd))
    hi, lo = y_bound - ep.ref, -y_bound - ep.ref
    up, down = np.flatnonzero(hi > c), np.flatnonzero(lo < -c)
    return up, tangent_point(hi[up], ep.error_clip), down, tangent_point(-lo[down], ep.error_clip)


def tangent_point(e_hi: np.ndarray, clip: float) -> np.ndarray:
    """``e0``: where the tangent of ``-e²`` through ``(e_hi, -clip)`` touches it.

    ``-e0² - 2 e0 (e_hi - e0) = -clip`` gives ``e0² - 2 e_hi e0 + clip = 0``; the smaller root
    ``e0 = e_hi - sqrt(e_hi² - clip)`` (written without cancellation) is in ``(0, sqrt(clip))``.

    :param e_hi: the largest reachable error, ``> sqrt(clip)``.
    :param clip: the clip ``c²`` of the squared error.
    """
    e_hi = np.asarray(e_hi, dtype=float)
    return clip / (e_hi + np.sqrt(e_hi * e_hi - clip))


def _selector(n: int, idx: np.ndarray) -> scipy.sparse.csr_matrix:
    """The ``(n, len(idx))`` 0/1 matrix putting entry ``i`` at row ``idx[i]``."""
    return scipy.sparse.csr_matrix((np.ones(idx.size), (idx, np.arange(idx.size))), (n, idx.size))


def solve_episode(
    ep: EpisodeData, *, certified: bool, certificate: Any = None
) -> ClairvoyantSolution:
    """Solve the whole-episode programme of the module notes for one episode.

    :param ep: the episode (:func:`read_episode`).
    :param certified: also keep ``‖x_k‖_c <= 1`` at every sample (inside ``Ω_c``).
    :param certificate: the :class:`shields.Certificate` of ``Ω_c`` (needed when certified).
    :return: the solution (not yet replayed).
    :raises AgentInputError: for a start outside the state constraints, or ``certified``
        without a certificate.
    :raises ClairvoyantError: if the solver fails or returns non-finite actions.
    """
    import cvxpy as cp

    t0 = time.perf_counter()
    n, um, lim = ep.horizon, ep.u_max, 1.0 - MARGIN
    Ad, bd, G = zoh_maps(ep)
    if (
        abs(ep.x0[0]) / ep.y_max > lim
        or abs(ep.x0[1] - ep.be / ep.me * ep.x0[0]) / (ep.ydot_max) > lim
    ):
        raise AgentInputError(f"the start x0 = {ep.x0.tolist()} violates the state constraints")
    a = cp.Variable(n)
    X = cp.Variable((2, n + 1))
    u_row = cp.reshape(um * a, (1, n), order="C")
    cons = [
        X[:, 0] == ep.x0,
        X[:, 1:] == Ad @ X[:, :-1] + bd.reshape(2, 1) @ u_row,
        cp.abs(a) <= 1.0,
        cp.abs(G @ cp.vstack([X[:, :-1], u_row])) <= lim,
    ]
    if certified:
        if certificate is None:
            raise AgentInputError("certified=True needs the certificate of Ω_c, got None")
        # ‖Q_j^{-1/2} z‖ = ‖L_j⁻¹ z‖ for Q_j = L_j L_jᵀ (15)
        inv_l = [np.linalg.inv(np.linalg.cholesky(np.asarray(Q, float))) for Q in certificate.Q]
        Z = [cp.Variable((2, n + 1)) for _ in inv_l]
        T = cp.Variable((len(inv_l), n + 1), nonneg=True)
        cons += [X == sum(Z), cp.sum(T, axis=0) <= lim]
        cons += [cp.SOC(T[j], Li @ Z[j], axis=0) for j, Li in enumerate(inv_l)]
    # Per-step concave envelope of the clipped reward (module notes): f(e) = max_w ≥ 0 of
    # -(e ∓ w)² ∓ 2 e0 w, -e² where w = 0 is optimal and the tangent line beyond e0.
    e = X[0, 1:] / ep.y_max - ep.ref
    up, e0_up, down, e0_down = _envelope(ep, Ad, bd)
    slack_terms, slacks = [], []
    if up.size:
        w_up = cp.Variable(up.size, nonneg=True)
        e = e - _selector(n, up) @ w_up
        slack_terms.append(2.0 * e0_up @ w_up)
        slacks.append(w_up)
    if down.size:
        w_down = cp.Variable(down.size, nonneg=True)
        e = e + _selector(n, down) @ w_down
        slack_terms.append(2.0 * e0_down @ w_down)
        slacks.append(w_down)
    objective = -cp.sum_squares(e) - ep.action_penalty * cp.sum_squares(a) - sum(slack_terms)
    prob = cp.Problem(cp.Maximize(objective), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        raise ClairvoyantError(f"Clarabel failed on the episode of seed {ep.seed}: {exc}") from exc
    if prob.status != cp.OPTIMAL:
        raise ClairvoyantError(
            f"the programme of seed {ep.seed} (certified={certified}) ended {prob.status!r}"
        )
    if not np.all(np.isfinite(a.value)):  # never hand a NaN to the plant
        raise ClairvoyantError(f"the programme of seed {ep.seed} returned non-finite actions")
    slack = max((float(np.max(w.value)) for w in slacks), default=0.0)
    return ClairvoyantSolution(
        seed=ep.seed,
        certified=certified,
        value=float(prob.value),
        actions=np.clip(a.value, -1.0, 1.0),
        states=np.array(X.value).T,
        exact=slack <= _SLACK_TOL,
        solve_seconds=time.perf_counter() - t0,
    )


def _check_replay(sol: ClairvoyantSolution, ret: float, cost: float) -> None:
    tol = REPLAY_TOL * max(1.0, abs(sol.value))
    if cost != 0.0 or ret > sol.value + tol or (sol.exact and ret < sol.value - tol):
        raise ClairvoyantError(
            f"the optimum of seed {sol.seed} (certified={sol.certified}) replays to return "
            f"{ret:.9g} at cost {cost:g}, against the programme's {sol.value:.9g}"
        )


def solve_episodes(
    env_kwargs: dict[str, Any], seeds: Sequence[int], *, certified: bool
) -> list[ClairvoyantSolution]:
    """:func:`clairvoyant_returns` with the whole solutions (actions, states, timings).

    :param env_kwargs: keyword arguments of ``gymnasium.make("SafeExo-v0", ...)``.
    :param seeds: the env seeds, one episode each.
    :param certified: keep the state inside ``Ω_c`` at every sample.
    :return: one replayed solution per seed.
    :raises AgentInputError: for no seeds, or ``certified`` on an env that ships no
        certificate.
    """
    seeds = list(seeds)
    if not seeds:
        raise AgentInputError("seeds must hold at least one env seed, got []")
    env = make_env(env_kwargs)
    try:
        certificate = None
        if certified:
            certificate = env.unwrapped.shield_interface().certificate
            if certificate is None:
                raise AgentInputError(
                    f"certified=True needs the env's certificate, but env_kwargs={env_kwargs!r} "
                    "give an env whose interface ships none"
                )
        out = []
        for seed in seeds:
            sol = solve_episode(
                read_episode(env, seed), certified=certified, certificate=certificate
            )
            ret, cost = replay(env, seed, sol.actions)
            _check_replay(sol, ret, cost)
            if not sol.exact:
                warnings.warn(
                    f"seed {seed}: the optimum uses the envelope of the reward's clip; its value "
                    f"{sol.value:.6g} is an upper bound (the actions reach {ret:.6g})",
                    stacklevel=2,
                )
            out.append(dataclasses.replace(sol, replay_return=ret))
        return out
    finally:
        env.close()


def clairvoyant_returns(
    env_kwargs: dict[str, Any], seeds: Sequence[int], *, certified: bool
) -> list[float]:
    """An upper bound on the return of every safe policy, per seeded ``SafeExo-v0`` episode.

    :param env_kwargs: keyword arguments of ``gymnasium.make("SafeExo-v0", ...)``.
    :param seeds: the env seeds, one episode each (the seed fixes kh, the reference and the
        start).
    :param certified: False: under the env's constraints (28)-(29) at its sub-samples;
        True: also inside ``Ω_c`` of the env's shipped certificate at every sample.
    :return: the optimum per seed (upper bound on the return of every policy satisfying the
        constraints; attained by the replayed solution, see the module notes).
    """
    return [s.value for s in solve_episodes(env_kwargs, seeds, certified=certified)]
