"""The composite norm (19)-(21) on one edge of the simplex: two ellipsoids, solved exactly.

For ``Q_a = L Lᵀ`` and ``L⁻¹ Q_b L⁻ᵀ = V diag(λ) Vᵀ``, the coordinates ``w = Vᵀ L⁻¹ x``
diagonalise both, so along the edge ``Q(γ) = γ Q_a + (1 - γ) Q_b``

    f(γ) = xᵀ Q(γ)⁻¹ x = Σ_i w_i² / d_i(γ),    d_i(γ) = λ_i + γ c_i,    c_i = 1 - λ_i,

a convex function of the weight ``γ ∈ [0, 1]`` of ``Q_a``. Its minimiser is found

* for ``n = 2`` with ``λ_1 < 1 < λ_2`` in closed form: ``f'(γ) = 0`` reads
  ``s_1 / d_1 = s_2 / d_2`` with ``s_i = |w_i| √|c_i|``, a linear equation whose root, clipped
  to ``[0, 1]``, is optimal (its left side falls with ``γ``);
* otherwise by Newton's method on a function with the same root as ``f'`` (see
  :func:`_newton`), bracketed: a step leaving the current bracket ``[lo, hi]`` is replaced by
  bisection, so it converges for every start.

Everything is lane arithmetic (:mod:`shields.lanes`): one row in floats or many in numpy.
An edge is given by its *parameters* ``(λ, c, k, k - 1, λ²)``, five lists of ``n`` numbers
in the lanes' kind (:mod:`shields.lane_constants`) with ``k_i = √|c_i|`` for the closed form
and ``k_i = [c_i > 0]`` for Newton (which alone reads the last two); :func:`edge_parameters`
computes them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from shields.lane_algebra import dot
from shields.lane_constants import UNIT
from shields.lanes import Lane, clip01, everywhere, narrow, negate, positive_rsqrt, where

_NEWTON_ITER = 80  # bracketed Newton on f'(γ); bisection alone would need about 53
_EPS = float(np.finfo(float).eps)
_BRACKET = 4.0 * _EPS  # a bracket this narrow holds the root to round-off


def closed_form_applies(lam: np.ndarray) -> bool:
    """Whether the closed form holds for ascending ``λ``: ``n = 2`` and ``λ_1 < 1 < λ_2``.

    :param lam: the generalised eigenvalues of the edge, ascending.
    """
    return lam.shape[-1] == 2 and bool(np.all((lam[..., 0] < 1.0) & (lam[..., 1] > 1.0)))


def edge_parameters(lam: np.ndarray, closed: bool) -> np.ndarray:
    """The rows ``(λ, c, k, k - 1, λ²)`` of an edge, shape ``(..., 5, n)``, for ascending
    ``λ (..., n)`` (the last two are read by Newton only, precomputed once per edge).

    :param lam: the generalised eigenvalues of ``Q_b`` relative to ``Q_a``.
    :param closed: parameters for the closed form (see :func:`closed_form_applies`), else for
        Newton.
    """
    c = 1.0 - lam
    k = np.sqrt(np.abs(c)) if closed else np.where(c > 0.0, 1.0, 0.0)
    return np.stack([lam, c, k, k - 1.0, lam * lam], axis=-2)


def edge_weight(w: Sequence[Lane], par: Sequence[Sequence[Lane]], closed: bool) -> Lane:
    """The optimal weight ``γ ∈ [0, 1]`` of ``Q_a`` on the edge (20).

    :param w: the diagonalised state, ``n`` lanes.
    :param par: the edge parameters of :func:`edge_parameters`.
    :param closed: use the closed form (the parameters must have been made for it).
    """
    if closed:
        lam, c, k = par[0], par[1], par[2]
        s1 = abs(w[0]) * k[0]
        s2 = abs(w[1]) * k[1]
        # The denominator s2 |c1| + s1 |c2| is ≥ 0 and vanishes only at w = 0, where the
        # numerator does too and any γ is optimal; adding TINY changes no other value.
        tiny = UNIT[s1.__class__ is np.ndarray].tiny
        return clip01((s1 * lam[1] - s2 * lam[0]) / (s2 * c[0] - s1 * c[1] + tiny))
    return _newton(w, par)


def _newton(w: Sequence[Lane], par: Sequence[Sequence[Lane]]) -> Lane:
    # f'(γ) = N(γ) - P(γ) with P = Σ_{c_i > 0} t_i, N = -Σ_{c_i < 0} t_i, t_i = w_i² c_i / d_i².
    # Newton runs on ψ = N^(-1/2) - P^(-1/2), which has the same root, falls strictly, and is
    # linear for one coordinate on each side (then one step is exact, as in the closed form).
    # The masks k_i and k_i - 1 pick the side of each term: P = Σ k_i t_i, N = Σ (k_i - 1) t_i.
    lam, c, k, km1, lam2 = par
    P0 = N0 = P1 = N1 = 0.0
    terms = []
    for wi, li, ci, pi, ni, l2 in zip(w, lam, c, k, km1, lam2, strict=True):
        a = wi * wi * ci
        t0 = a / l2  # t_i(0); t_i(1) = a
        P0, N0 = P0 + pi * t0, N0 + ni * t0
        P1, N1 = P1 + pi * a, N1 + ni * a
        terms.append((li, ci, a, pi, ni))
    # f' rises: f'(0) ≥ 0 puts the optimum at 0, f'(1) ≤ 0 at 1, otherwise it is interior.
    inside = (N0 < P0) & (N1 > P1)
    if inside is False:  # a row of floats whose optimum is an end
        return where(N0 >= P0, 0.0, 1.0)
    lo, hi = 0.0 * P0, 0.0 * P0 + 1.0
    # start at the secant root of ψ through γ = 0 and 1 (inside, ψ(0) = s0 > 0 > s1 = ψ(1)
    # unless the sums underflow, as for |x| below about 1e-154: then s0 = s1 = 0)
    _, rN, _, rP = positive_rsqrt(N0, P0)
    s0 = rN - rP
    _, rN, _, rP = positive_rsqrt(N1, P1)
    s1 = rN - rP
    ok = inside & (s0 > s1)
    g = clip01(s0 / (s0 - s1 if ok is True else where(ok, s0 - s1, 1.0)))
    # Below, `x if c is True else where(c, x, y)` and the like skip where's call on a row of
    # floats, which runs the loop only while unsettled (where would pick the same value).
    settled = False if inside is True else negate(inside)
    for _ in range(_NEWTON_ITER):
        if settled is not False and everywhere(settled):
            break
        P = N = dP = dN = 0.0
        for li, ci, ai, pi, ni in terms:
            d = li + g * ci  # > 0: a convex combination of 1 and λ_i > 0
            t = ai / (d * d)
            dt = t * ci / d  # -t'/2
            P = P + pi * t
            dP = dP + pi * dt
            N = N + ni * t
            dN = dN + ni * dt
        lo, hi = narrow(N < P, N > P, g, lo, hi)
        P, rP, N, rN = positive_rsqrt(P, N)
        slope = rN * dN / N - rP * dP / P  # ψ' < 0
        down = slope < 0.0
        gn = g - (rN - rP) / (slope if down is True else where(down, slope, -1.0))
        newton = (gn >= lo) & (gn <= hi)
        if newton is not True:
            gn = where(newton, gn, 0.5 * (lo + hi))
        # Quadratic convergence: after a Newton step of at most 1e-9 the error is round-off.
        done = (newton & (abs(gn - g) <= 1e-9)) | (hi - lo <= _BRACKET)
        g = gn if settled is False else where(settled, g, gn)
        settled = settled | done
    return g if inside is True else where(inside, g, where(N0 >= P0, 0.0, 1.0))


def edge_value(
    w: Sequence[Lane], par: Sequence[Sequence[Lane]], g: Lane
) -> tuple[Lane, list[Lane]]:
    """``(f(γ), v)`` with ``v_i = w_i / d_i(γ)``: the value (20) at ``γ`` and ``z`` in the
    edge's coordinates (``z = Q(γ)⁻¹ x = Tᵀ v`` for ``w = T x``).

    :param w: the diagonalised state, ``n`` lanes.
    :param par: the edge parameters of :func:`edge_parameters`.
    :param g: the weight ``γ`` of ``Q_a``.
    """
    lam, c = par[0], par[1]
    if len(w) == 2:  # the planar case written out: an exoskeleton norm costs a quarter less
        v = [w[0] / (lam[0] + g * c[0]), w[1] / (lam[1] + g * c[1])]
        return w[0] * v[0] + w[1] * v[1], v  # dot(w, v)
    v = [wi / (li + g * ci) for wi, li, ci in zip(w, lam, c, strict=True)]
    return dot(w, v), v
