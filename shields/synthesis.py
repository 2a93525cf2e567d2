"""Offline synthesis of a certificate: ellipsoids (30)-(33), then the estimator (34).

For each direction ``x_j`` one SDP (33) finds the widest ellipsoid ``{xᵀ Q_j⁻¹ x <= 1}`` along
``x_j`` that lies in the constraint set (30)-(31) and is invariant, with decay rate ``α0``,
under every closed-loop vertex ``Ac_i`` of the backup ``u = k y`` (27). Then one SDP (34),
jointly linear in the estimator coefficients ``â`` and the rate ``α``, picks the observable
canonical ``A0`` whose error decays fastest in every ``‖·‖_qj``, hence in ``‖·‖_c``.

Choice of ``â``. The optimum of (34) is flat: a whole curve of ``â`` reaches (nearly) the same
``α*`` (on the paper's example, ``â1`` anywhere in about ``[12, 15.7]``). A second stage makes
the answer reproducible: at ``α = α* (1 - ALPHA_SLACK)`` it takes the ``â`` of least Euclidean
norm (a strictly convex objective, so a unique point: the least stiff estimator filters that
reach the rate). The reported ``α`` is then the exact rate of that ``â`` (a generalized
eigenvalue problem, no solver), which lies in ``[α* (1 - ALPHA_SLACK), α*]``.

Every solution is re-verified with eigenvalues (:meth:`Certificate.check`) before it is
returned; a solution that fails is refused.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shields.certificate import CHECK_TOL, Certificate
from shields.errors import CertificateError, InfeasibleSynthesisError, PlantSpecError
from shields.lmi import decay_rate
from shields.plant import SafetySpec, UncertainPlant, canonical_form
from shields.problem import SynthesisProblem

#: Relative amount of ``α*`` given up in the second stage of (34) to pick a unique ``â``.
ALPHA_SLACK = 1e-6
#: ``Q_j ⪰ EPS_Q (ū/k)² I`` keeps each ``Q_j`` invertible (its inverse defines the norm (15)).
EPS_Q = 1e-9
#: A rate below ``ALPHA_MIN * max(1, |â|)`` is numerically zero: no estimator decay.
ALPHA_MIN = 1e-6
_OK = ("optimal", "optimal_inaccurate")


def _cp() -> Any:
    import cvxpy as cp

    return cp


def _sym(M: Any) -> Any:
    # cvxpy only accepts PSD constraints on expressions it can see are symmetric.
    return (M + M.T) / 2


def _problem(
    problem: SynthesisProblem | None,
    plant: UncertainPlant | None,
    spec: SafetySpec | None,
    k: float | None,
    directions: Any,
    alpha0: float | None,
) -> SynthesisProblem:
    given = {"plant": plant, "spec": spec, "k": k, "directions": directions, "alpha0": alpha0}
    if problem is None:
        missing = [name for name, v in given.items() if v is None]
        if missing:
            raise TypeError(
                "synthesize() needs a SynthesisProblem, e.g. "
                "shields.synthesize(safe_exo_env.exo.paper_problem()), or all of plant, spec, k, "
                f"directions, alpha0 as keywords; missing: {', '.join(missing)}"
            )
        return SynthesisProblem(**given)  # type: ignore[arg-type]
    if not isinstance(problem, SynthesisProblem):
        raise TypeError(f"problem must be a SynthesisProblem, got {type(problem).__name__}")
    fields = problem.__dict__ | {name: v for name, v in given.items() if v is not None}
    return SynthesisProblem(**fields)


def precheck(p: SynthesisProblem) -> None:
    """Refuse a problem for the reasons that need no solver, stated in the user's terms: the
    rule :func:`synthesize` applies first, and ``safe-exo check-plant`` reports.

    :param p: the synthesis problem.
    :raises InfeasibleSynthesisError: for a first-order plant, or a backup loop whose slowest
        closed-loop pole at some vertex is not left of ``-alpha0``.
    :raises PlantSpecError: for an all-zero constraint row.
    """
    if p.plant.order == 1:
        raise InfeasibleSynthesisError(
            "plant order 1: (34) is unbounded (A0 = -â1 gives any rate α = â1), and no "
            "estimator is needed since the state x1 = y is measured"
        )
    for i, f in enumerate(p.spec.F):
        if not np.any(f != 0.0):
            raise PlantSpecError(
                f"constraint row F[{i}] = {f.tolist()} is all zeros: |0·x| <= 1 constrains "
                "nothing; remove it"
            )
    for i, A in enumerate(p.plant.closed_loop(p.k)):
        poles = np.linalg.eigvals(A)
        worst = poles[np.argmax(poles.real)]
        if worst.real > -p.alpha0 + 1e-9 * max(1.0, float(np.abs(poles).max())):
            pole = f"{worst.real:.6g}" if worst.imag == 0 else f"{complex(worst):.6g}"
            fix = (
                "the backup loop is unstable there: change k"
                if worst.real >= 0.0
                else f"change k or lower alpha0 below {-worst.real:.6g}"
            )
            raise InfeasibleSynthesisError(
                f"closed-loop vertex {i} (a = {p.plant.a[i].tolist()}, b = "
                f"{p.plant.b[i].tolist()}) with backup gain k = {p.k:g} has a pole at {pole}, "
                f"whose real part is above -alpha0 = {-p.alpha0:g}, so it cannot decay at rate "
                f"alpha0 = {p.alpha0:g}; {fix}"
            )


def _decay_feasible(Ac: np.ndarray, rate: float) -> bool:
    """Is there a common ``Q ⪰ I`` with ``Ac_i Q + Q Ac_iᵀ + 2 rate Q ⪯ 0`` for all ``i``?"""
    cp = _cp()
    n = Ac.shape[1]
    Q = cp.Variable((n, n), symmetric=True)
    cons = [Q >> np.eye(n)] + [_sym(A @ Q + Q @ A.T + 2 * rate * Q) << 0 for A in Ac]
    prob = cp.Problem(cp.Minimize(cp.trace(Q)), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return False
    return prob.status in _OK


def _common_rate(Ac: np.ndarray, hi: float, iters: int = 25) -> float:
    """Largest rate a common quadratic Lyapunov function certifies (bisection in [lo, hi])."""
    # Q = I certifies rate -max_i λ_max(sym(Ac_i)); the spectral abscissa bounds it above.
    lo = -max(float(np.linalg.eigvalsh((A + A.T) / 2).max()) for A in Ac)
    for _ in range(iters):
        mid = (lo + hi) / 2.0
        lo, hi = (mid, hi) if _decay_feasible(Ac, mid) else (lo, mid)
    return lo


def _explain_ellipsoid(p: SynthesisProblem, j: int, status: str) -> str:
    Ac = p.plant.closed_loop(p.k)
    x = p.directions[j].tolist()
    head = f"ellipsoid SDP (33) for direction x_{j + 1} = {x} (numbered from 1): solver {status}"
    if not _decay_feasible(Ac, p.alpha0):
        abscissa = min(-float(np.linalg.eigvals(A).real.max()) for A in Ac)
        best = _common_rate(Ac, abscissa)
        why = (
            f"the decay LMIs Ac_i Q + Q Ac_iᵀ + 2 alpha0 Q ⪯ 0 alone have no common solution over "
            f"the {len(Ac)} closed-loop vertices with k = {p.k:g}, alpha0 = {p.alpha0:g} "
            "(each vertex is stable enough, but no single quadratic Lyapunov function serves "
            "them all)"
        )
        if best <= 0.0:
            return (
                f"{head}; {why}; the best common rate is about {best:.4g}, so not even a "
                "rate of 0 is certifiable: change k or narrow the uncertainty"
            )
        return (
            f"{head}; {why}; the largest certifiable rate is about {best:.4g}: lower alpha0 "
            "below it, change k or narrow the uncertainty"
        )
    eps = EPS_Q * p.spec.u_max**2 / p.k**2
    rows = [i for i, f in enumerate(p.spec.F) if eps * float(f @ f) >= 1.0]
    culprit = (
        f"which the constraint rows F{rows} forbid (|f_i|² eps >= 1: badly scaled against ū/|k|)"
        if rows
        else "which the solver could not reconcile numerically"
    )
    return (
        f"{head}; the decay LMIs alone are feasible, so the bounds (30)-(31) are the obstacle: "
        f"they must leave room for Q ⪰ eps I, eps = {EPS_Q:g} ū²/k² = {eps:.3g}, {culprit}; "
        "rescale the state or the constraint rows"
    )


def _ellipsoid(p: SynthesisProblem, j: int, verbose: bool) -> tuple[np.ndarray, float]:
    """SDP (33) for direction ``x_j``; returns ``(Q_j, ρ_j)`` with (30)-(31) held exactly."""
    cp = _cp()
    n = p.plant.order
    x = p.directions[j]
    c0 = p.plant.c0
    out_bound = p.spec.u_max**2 / p.k**2
    Q = cp.Variable((n, n), symmetric=True)
    rho = cp.Variable()
    block = cp.bmat([[cp.reshape(rho, (1, 1), order="C"), x[None, :]], [x[:, None], Q]])
    cons = [Q >> EPS_Q * out_bound * np.eye(n), _sym(block) >> 0]
    cons += [f @ Q @ f <= 1.0 for f in p.spec.F]
    cons.append(c0 @ Q @ c0 <= out_bound)
    cons += [_sym(A @ Q + Q @ A.T + 2 * p.alpha0 * Q) << 0 for A in p.plant.closed_loop(p.k)]
    prob = cp.Problem(cp.Minimize(rho), cons)
    try:
        prob.solve(solver=cp.CLARABEL, verbose=verbose)
    except cp.error.SolverError as exc:
        raise InfeasibleSynthesisError(
            _explain_ellipsoid(p, j, f"failed ({type(exc).__name__}, usual when infeasible)")
        ) from exc
    if prob.status not in _OK or Q.value is None:
        raise InfeasibleSynthesisError(_explain_ellipsoid(p, j, f"status '{prob.status}'"))
    Qj = (Q.value + Q.value.T) / 2.0
    # (33)'s decay LMI is homogeneous in Q, so shrinking Q by the solver's tiny excess makes
    # (30)-(31) hold exactly without touching the decay rate.
    worst = max([float(f @ Qj @ f) for f in p.spec.F] + [float(c0 @ Qj @ c0) / out_bound])
    if worst > 1.0:
        Qj = Qj / worst
    rho_j = float(x @ np.linalg.solve(Qj, x))
    return Qj, rho_j


def _estimator_sdp(
    Qs: list[np.ndarray], n: int, alpha: float | None, verbose: bool
) -> tuple[str, np.ndarray | None, float | None]:
    """(34): ``alpha=None`` maximises α; a given ``alpha`` minimises ``‖â‖²`` at that rate."""
    cp = _cp()
    a_hat = cp.Variable(n)
    shift = canonical_form(np.zeros(n), np.zeros(n))[0]
    e1 = np.eye(n)[0]
    A0 = shift - cp.reshape(a_hat, (n, 1), order="C") @ e1[None, :]
    rate = cp.Variable() if alpha is None else alpha
    cons = [_sym(A0 @ Q + Q @ A0.T + 2 * rate * Q) << 0 for Q in Qs]
    objective = cp.Maximize(rate) if alpha is None else cp.Minimize(cp.sum_squares(a_hat))
    prob = cp.Problem(objective, cons)
    try:
        prob.solve(solver=cp.CLARABEL, verbose=verbose)
    except cp.error.SolverError as exc:
        return f"error ({exc})", None, None
    if prob.status not in _OK or a_hat.value is None:
        return prob.status, None, None
    value = float(rate.value) if alpha is None else alpha
    return prob.status, np.array(a_hat.value, dtype=float), value


def _estimator(Qs: list[np.ndarray], n: int, verbose: bool) -> tuple[np.ndarray, float]:
    status, a_star, alpha_star = _estimator_sdp(Qs, n, None, verbose)
    if a_star is None or alpha_star is None:
        raise InfeasibleSynthesisError(
            f"estimator SDP (34) failed: solver status '{status}' (with the Q_j of (33) fixed, "
            "maximising alpha over the observable canonical A0)"
        )
    _, a_min, _ = _estimator_sdp(Qs, n, alpha_star * (1.0 - ALPHA_SLACK), verbose)
    candidates = [a for a in (a_min, a_star) if a is not None]
    rates = [decay_rate(canonical_form(a, np.zeros(n))[0], Qs) for a in candidates]
    # Prefer the reproducible least-norm â unless the solver inaccuracy cost it real rate.
    best = (
        0 if rates[0] >= max(rates) - 10 * ALPHA_SLACK * abs(alpha_star) else int(np.argmax(rates))
    )
    a_hat, alpha = candidates[best], rates[best]
    if not alpha > ALPHA_MIN * max(1.0, float(np.abs(a_hat).max())):
        raise InfeasibleSynthesisError(
            f"estimator SDP (34) gives alpha = {alpha:.3g}, numerically zero: no observable "
            "canonical A0 makes the estimator error decay in the composite norm of these "
            "ellipsoids, so the barrier estimate (35) would never tighten; use alpha0 > 0 "
            "in (33) so that the backup loop itself decays"
        )
    return a_hat, alpha


def synthesize(
    problem: SynthesisProblem | None = None,
    *,
    plant: UncertainPlant | None = None,
    spec: SafetySpec | None = None,
    k: float | None = None,
    directions: Any = None,
    alpha0: float | None = None,
    tol: float = CHECK_TOL,
    verbose: bool = False,
) -> Certificate:
    """Synthesize a certificate: one SDP (33) per direction, then the estimator SDP (34).

    Call it with a problem, ``synthesize(paper_problem())``, or with all the pieces as
    keywords; keywords given alongside a problem override its fields.

    :param problem: plant, spec, backup gain, directions and ``α0``.
    :param plant: the uncertain plant (overrides the problem's).
    :param spec: the safety spec (28)-(29).
    :param k: the backup gain of ``u = k y``.
    :param directions: the ``x_j`` of (32), one ellipsoid each.
    :param alpha0: the decay rate of (33).
    :param tol: relative tolerance of the eigenvalue check of every LMI (see
        :meth:`Certificate.check`).
    :param verbose: pass ``verbose`` to the solver.
    :raises InfeasibleSynthesisError: the LMIs have no solution (the message says which
        condition blocks them) or the solution fails the numerical check.
    :raises PlantSpecError: malformed inputs.
    """
    p = _problem(problem, plant, spec, k, directions, alpha0)
    precheck(p)
    pairs = [_ellipsoid(p, j, verbose) for j in range(p.directions.shape[0])]
    Qs = [Q for Q, _ in pairs]
    a_hat, alpha = _estimator(Qs, p.plant.order, verbose)
    try:
        cert = Certificate(
            Q=Qs,
            rho=[r for _, r in pairs],
            a_hat=a_hat,
            A0=canonical_form(a_hat, np.zeros(p.plant.order))[0],
            alpha=alpha,
            alpha0=p.alpha0,
            k=p.k,
            u_max=p.spec.u_max,
            spec=p.spec,
            plant=p.plant,
            directions=p.directions,
        )
        cert.check(tol)
    except CertificateError as exc:
        raise InfeasibleSynthesisError(
            f"the solver's solution fails the numerical check, refusing it: {exc}"
        ) from exc
    return cert
