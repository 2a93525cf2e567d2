"""Sampled-data soundness of the hybrid shield: how far the barrier can rise within one period.

The paper's switch (Fig. 2-3) is continuous-time. In an env the action is held for a period
``h`` and ``B̂`` is checked only at samples, so two things must be bounded.

**Nominal step.** Write ``N = ‖x‖_c``. On the boundary ``N = 1`` the outward normal is
``g = v / h(v)`` for a dual direction ``v`` with support function ``h(v) = max_j sqrt(vᵀQ_j v)``,
and the support point is ``Q_j v / h(v)`` for an ellipsoid ``j`` attaining the max. So at a
state of level ``r`` and any held ``|u| ≤ ū`` at vertex ``i``::

    Ṅ ≤ ρ_i(r) = max_j max_v { r · vᵀ A_i Q_j v + ū vᵀ b_i : vᵀQ_j v = 1, vᵀQ_l v ≤ 1 ∀ l }

a non-convex quadratic programme whose Shor (SDP) relaxation is an upper bound; it is solved
once, offline, here (no solver on the per-step path). ``ρ(r) = max_i ρ_i(r)`` is convex in
``r``, so on ``[r_lo, 1]`` it lies below the chord ``ρ(1) + s (1 − r)``. The comparison ODE
``Ṅ ≤ ρ(1) + s (1 − N)`` then gives the rise margin ``m = ρ(1) (e^{s h} − 1) / s``: a state with
``N ≤ 1 − m`` at a sample stays in ``Ω_c`` for the whole period, whatever the action.

**Backup step.** The backup is ``u = k y_k`` held, not ``k y(t)``. The mismatch is
``k (y_k − y(t))`` with ``|y(t) − y_k| ≤ Ẏ h + ε_y`` (``Ẏ`` bounds ``|ẏ|`` over ``Ω_c``, ``ε_y``
the error of the measured ``y_k``), so on the boundary
``Ṅ ≤ σ = max_{i,j,v} { vᵀ A_ci Q_j v + |k| (Ẏ h + ε_y) · vᵀ b_i }``. When ``σ < 0`` no
trajectory can leave ``Ω_c`` under the held backup; otherwise the period is refused.

**Backup band.** The same bound holds for any held ``u = k y_k + δ`` with ``|δ| ≤ δ̄``: the
mismatch is then at most ``D = |k| (Ẏ h + ε_y) + δ̄``, and ``σ(D)`` (the relaxation with ``D``
in place of the hold error) is convex and non-decreasing in ``D`` (a maximum of functions
affine in ``D`` with non-negative slopes ``vᵀ b``). :func:`backup_band` finds by bisection the
largest ``δ̄`` with ``σ(D) ≤ r`` for a stated rate ``r < 0``: in backup mode a proposal may then
pass, clipped into ``[k y_k − δ̄, k y_k + δ̄]``, and ``Ω_c`` stays invariant (``δ̄ = 0`` is the
paper's backup).

**Coefficients that vary in time** (``kh_rate_bound``, :mod:`shields.drift`). Every bound here is a
rate at an instant, not a map over a whole period: ``ρ_i(r)``, ``σ`` and ``Ẏ`` maximise over
directions ``v`` an expression that, for a fixed ``v``, is affine in ``(A(p), b(p))`` plus a ``|vᵀ
b(p)|`` term, so convex in the coefficients ``p``; a maximum of convex functions is convex, its
supremum over the polytope sits at a vertex, and each vertex's exact value lies below its
relaxation: ``ρ_p(r) ≤ max_i ρ_i(r)`` for every ``p`` in the polytope. The comparison ODE ``Ṅ ≤ ρ(1)
+ s (1 − N)`` needs that bound only at each instant, so ``m`` holds along any path ``p(t)`` in the
polytope, however fast; likewise ``σ < 0`` keeps ``Ω_c`` invariant under the held backup for
time-varying ``p`` (the ellipsoids' LMIs (33) share one ``Q_j`` over the vertices). ``Ÿ`` of the
estimator's hold bound (:meth:`Certificate.output_derivative_bound`) is a vertex maximum of ``c0 A²
x + c0 A b u``, affine in ``p`` while ``a1`` and ``b1`` stay fixed (which :mod:`shields.drift`
requires). So no margin changes under drift; only ``B̂`` gains the remainder ``R_k``.


**Thresholds.** With ``B̂ ≥ B`` (see :mod:`shields.estimator`), switching to backup when
``B̂ ≥ B̄_eff = min(B̄, −m)`` keeps every nominal step inside ``Ω_c``; the return threshold
keeps the user's hysteresis width: ``B_eff = B̄_eff − (B̄ − B_)``. A period is refused when
``m`` is not small, when ``σ ≥ 0``, or when ``B_eff`` lies below the floor ``d_∞ − 1`` that
``B̂`` can never go under (the shield would never hand control back).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from shields.certificate import Certificate
from shields.errors import SampledDataError, ShieldConfigError
from shields.estimator import EstimatorModel
from shields.lane_constants import in_kinds

#: The level down to which the chord bound on ρ(r) is valid; margins beyond 1 − R_LO are refused.
R_LO = 0.5
#: Added to every relaxation value: the SDP solver's optimality tolerance, made one-sided.
SDP_SAFETY = 1e-6


def _boundary_rate(cert: Certificate, A: np.ndarray, b: np.ndarray, r: float, lin: float) -> float:
    """``max_{j,v} r·vᵀ A Q_j v + lin·vᵀ b`` over the boundary dual directions (Shor relaxation),
    solved once per certificate and arguments (:meth:`Certificate.remembered`): a shield built
    for every evaluation episode, or a band's bisection for another period, would otherwise
    solve the same SDPs again."""
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    key = ("boundary_rate", A.shape, A.tobytes(), b.tobytes(), np.array([r, lin], float).tobytes())
    return cert.remembered(key, lambda: _solve_boundary_rate(cert, A, b, float(r), float(lin)))


def _solve_boundary_rate(
    cert: Certificate, A: np.ndarray, b: np.ndarray, r: float, lin: float
) -> float:
    n = A.shape[0]
    Qs = cert.Q
    best = -np.inf
    for j, Qj in enumerate(Qs):
        W = cp.Variable((n + 1, n + 1), symmetric=True)
        V, v = W[:n, :n], W[:n, n]
        M = A @ Qj
        M = 0.5 * (M + M.T)
        cons = [W >> 0, W[n, n] == 1, cp.trace(Qj @ V) == 1]
        cons += [cp.trace(Ql @ V) <= 1 for l, Ql in enumerate(Qs) if l != j]
        # The quadratic part is even in v, so the |vᵀb| term may be taken with vᵀb ≥ 0.
        cons.append(b @ v >= 0)
        prob = cp.Problem(cp.Maximize(r * cp.trace(M @ V) + lin * (b @ v)), cons)
        prob.solve(solver=cp.CLARABEL)
        if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or prob.value is None:
            raise SampledDataError(
                f"the growth-rate relaxation for ellipsoid {j} did not solve ({prob.status})"
            )
        value = float(prob.value)
        best = max(best, value + SDP_SAFETY * (1.0 + abs(value)))
    return best


@dataclass(frozen=True)
class GrowthBounds:
    """Period-independent growth rates of ``‖x‖_c`` on ``∂Ω_c``.

    :param rate_at_boundary: ``ρ(1)``, the largest rise rate under any admissible input.
    :param chord_slope: ``s``, with ``ρ(r) ≤ ρ(1) + s (1 − r)`` for ``r ∈ [R_LO, 1]``.
    """

    rate_at_boundary: float
    chord_slope: float

    @classmethod
    def compute(cls, cert: Certificate) -> GrowthBounds:
        """Solve the relaxations at ``r = 1`` and ``r = R_LO`` (offline, a few SDPs).

        :param cert: the certificate enforced.
        """
        plant = cert.plant
        vertices = list(zip(plant.A, plant.b, strict=True))
        rho1 = max(_boundary_rate(cert, A, b, 1.0, cert.u_max) for A, b in vertices)
        rho_lo = max(_boundary_rate(cert, A, b, R_LO, cert.u_max) for A, b in vertices)
        return cls(rate_at_boundary=rho1, chord_slope=max(0.0, (rho_lo - rho1) / (1.0 - R_LO)))

    def rise_margin(self, h: float) -> float:
        """``m(h)``: starting at ``N ≤ 1 − m`` keeps ``N ≤ 1`` for one period of any input.

        :param h: the period (s).
        """
        rho, s = max(self.rate_at_boundary, 0.0), self.chord_slope
        return rho * h if s == 0.0 else rho * np.expm1(s * h) / s


@dataclass(frozen=True)
class SampledDataMargin:
    """Everything the shield needs to be sound at period ``h``.

    :param h: control period (s).
    :param rise: ``m``, the rise margin of a nominal step.
    :param backup_rate: ``σ`` (< 0), the boundary rate under the held backup.
    :param estimator_floor: ``d_∞ − 1``, the lowest value ``B̂`` can take.
    :param b_upper: ``B̄_eff``, the switch-to-backup threshold actually used.
    :param b_lower: ``B_eff``, the return-to-nominal threshold actually used.
    :param band: ``δ̄ ≥ 0``, the backup band (0: the paper's backup).
    :param band_rate: the boundary rate ``σ(D)`` the band keeps (``backup_rate`` without one).
    """

    h: float
    rise: float
    backup_rate: float
    estimator_floor: float
    b_upper: float
    b_lower: float
    band: float = 0.0
    band_rate: float | None = None
    #: ``(b_lower, b_upper, band)`` in both lane kinds (:mod:`shields.lane_constants`).
    numbers: tuple[Any, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        numbers = in_kinds((self.b_lower, self.b_upper, self.band))
        object.__setattr__(self, "numbers", numbers)  # derived once: the class is frozen


def sampled_data_margin(
    model: EstimatorModel,
    *,
    b_upper: float,
    b_lower: float,
    growth: GrowthBounds | None = None,
    band_rate: float | None = None,
) -> SampledDataMargin:
    """Thresholds for the estimator's period that are no looser than the sampled-data bounds
    allow. The certificate, the period ``h``, ``ε_y`` and ``d_∞`` are the estimator's own
    (:class:`shields.estimator.EstimatorModel`), so each enters the shield once.

    :param model: the estimator model: its certificate, period, output error and ``d_∞``.
    :param b_upper: the user's ``B̄`` (``B_ < B̄ ≤ 0``).
    :param b_lower: the user's ``B_`` (``−1 < B_``).
    :param growth: precomputed :class:`GrowthBounds` (computed here if omitted).
    :param band_rate: ``r < 0``: also compute the backup band :func:`backup_band` keeping
        ``σ ≤ r``; None: no band.
    :raises ShieldConfigError: for thresholds out of order.
    :raises SampledDataError: when no sound margin exists at this period.
    """
    if not (-1.0 < b_lower < b_upper <= 0.0):
        raise ShieldConfigError(
            f"thresholds must satisfy -1 < b_lower < b_upper <= 0, got b_lower={b_lower!r}, "
            f"b_upper={b_upper!r}"
        )
    cert, h, output_error = model.cert, model.h, model.output_error
    growth = growth or GrowthBounds.compute(cert)
    rise = growth.rise_margin(h)
    if rise >= 1.0 - R_LO:
        raise SampledDataError(
            f"period h={h} s is too long: one nominal step can raise ‖x‖_c by up to {rise:.3f} "
            f"(rate {growth.rate_at_boundary:.3f}/s at ∂Ω_c); a sound margin needs < {1 - R_LO}. "
            "Use a shorter control period."
        )
    hold_error = abs(cert.k) * (cert.output_derivative_bound(1) * h + output_error)
    sigma = backup_boundary_rate(cert, hold_error)
    if sigma >= 0.0:
        raise SampledDataError(
            f"period h={h} s is too long for the held backup u = k·y_k: the sample-and-hold "
            f"mismatch (|k|·(Ẏ·h + ε_y) = {hold_error:.3f}) lets ‖x‖_c grow on ∂Ω_c at rate "
            f"{sigma:.3f} >= 0, so Ω_c is not invariant. Use a shorter control period."
        )
    upper = min(b_upper, -rise)
    lower = upper - (b_upper - b_lower)
    floor = model.foh_bound_limit - 1.0
    if lower <= floor:
        raise SampledDataError(
            f"period h={h} s leaves no room to hand control back: the return threshold "
            f"{lower:.4f} is below the estimator's floor {floor:.4f} (first-order-hold error "
            f"bound {model.foh_bound_limit:.4f}). Use a shorter control period or a narrower "
            "hysteresis."
        )
    band = 0.0 if band_rate is None else backup_band(cert, hold_error, rate=band_rate)
    return SampledDataMargin(
        h=float(h),
        rise=float(rise),
        backup_rate=float(sigma),
        estimator_floor=float(floor),
        b_upper=float(upper),
        b_lower=float(lower),
        band=float(band),
        band_rate=None if band_rate is None else float(band_rate),
    )


def backup_boundary_rate(cert: Certificate, deviation: float) -> float:
    """``σ(D)``: the largest growth rate of ``‖x‖_c`` on ``∂Ω_c`` under a held backup whose
    force is within ``D`` of ``k·y(t)`` (Shor relaxation, an upper bound; offline).

    :param cert: the certificate enforced.
    :param deviation: ``D ≥ 0``, the bound on ``|u − k y(t)|``.
    """
    return max(
        _boundary_rate(cert, A, b, 1.0, deviation)
        for A, b in zip(cert.plant.closed_loop(cert.k), cert.plant.b, strict=True)
    )


def backup_band(cert: Certificate, hold_error: float, *, rate: float, rtol: float = 1e-3) -> float:
    """The largest ``δ̄ ≥ 0`` (to ``rtol``, from below) with ``σ(hold_error + δ̄) ≤ rate``.

    ``σ`` is non-decreasing in the deviation (module docstring), so bisection over ``δ̄`` is
    exact up to its tolerance, and the value returned is always on the feasible side. Each
    ``σ`` is solved once per certificate (:func:`_boundary_rate`), so a second shield on the
    same certificate object and arguments repeats none of the SDPs.

    :param cert: the certificate enforced.
    :param hold_error: ``|k| (Ẏ h + ε_y)``, the held backup's own mismatch.
    :param rate: ``r < 0``, the boundary rate the band must keep.
    :param rtol: relative width of the final bracket.
    :return: ``δ̄``.
    :raises ShieldConfigError: for a rate that is not negative, or one that even the plain
        backup does not keep (no band can: asking for it silently would give none).
    """
    if not np.isfinite(rate) or rate >= 0.0:
        raise ShieldConfigError(f"band rate must be finite and < 0 (1/s), got {rate!r}")
    plain = backup_boundary_rate(cert, float(hold_error))
    if plain > rate:
        raise ShieldConfigError(
            f"backup_band_rate={rate!r} 1/s is stricter than the plain backup's own boundary "
            f"rate σ = {plain:.4g} 1/s on this certificate (its held mismatch {hold_error:.4g}): "
            f"no band keeps it. Choose a rate above {plain:.4g}, or leave the band off "
            "(backup_band_rate=None)"
        )
    return _bisect_band(cert, float(hold_error), float(rate), rtol)


def _bisect_band(cert: Certificate, hold_error: float, rate: float, rtol: float) -> float:
    lo, hi = 0.0, cert.u_max
    while backup_boundary_rate(cert, hold_error + hi) <= rate:  # find a bracket
        lo, hi = hi, 2.0 * hi
        if hi > 1e3 * cert.u_max:
            return lo
    while hi - lo > rtol * max(hi, 1e-12):
        mid = 0.5 * (lo + hi)
        if backup_boundary_rate(cert, hold_error + mid) <= rate:
            lo = mid
        else:
            hi = mid
    return lo
