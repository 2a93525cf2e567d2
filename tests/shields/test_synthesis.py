"""Synthesis (30)-(34): the paper's figures, LMIs by independent eigenvalue checks, failures."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safe_exo_env.exo import PAPER_A_HAT, exo_plant, paper_problem
from shields import Certificate, synthesize
from shields.errors import InfeasibleSynthesisError, PlantSpecError, ShieldError
from shields.plant import SafetySpec, UncertainPlant
from shields.problem import SynthesisProblem

SHIPPED = Path(__file__).resolve().parents[2] / "safe_exo_env" / "data" / "exo_certificate.json"


def companion(coeffs: np.ndarray) -> np.ndarray:
    """``[[-c1, 1, 0..], [-c2, 0, 1..], .., [-cn, 0..]]`` built by hand, not by the package."""
    n = len(coeffs)
    A = np.diag(np.ones(n - 1), 1)
    A[:, 0] = -np.asarray(coeffs, dtype=float)
    return A


def lyap_max_eig(A: np.ndarray, Q: np.ndarray, rate: float) -> float:
    return float(np.linalg.eigvalsh(A @ Q + Q @ A.T + 2.0 * rate * Q).max())


def exact_rate(A: np.ndarray, Qs: list[np.ndarray]) -> float:
    """Largest rate for ``A`` in every ``Q``: via the symmetric ``Q^{-1/2} (.) Q^{-1/2}`` form."""
    rates = []
    for Q in Qs:
        w, V = np.linalg.eigh(Q)
        R = V @ np.diag(w**-0.5) @ V.T
        S = R @ (A @ Q + Q @ A.T) @ R
        rates.append(-np.linalg.eigvalsh((S + S.T) / 2).max() / 2.0)
    return min(rates)


@pytest.fixture(scope="module")
def paper() -> Certificate:
    return synthesize(paper_problem())


def third_order_problem() -> SynthesisProblem:
    return SynthesisProblem(
        plant=UncertainPlant.from_intervals([[6, 7], [11, 12], [5, 6]], [[0, 0], [0, 0], [5, 7]]),
        spec=SafetySpec(F=[[0.0, 0.5, 0.0], [0.0, 0.0, 0.2]], u_max=1.0),
        k=-0.5,
        directions=[[1, 0, 0], [1, 1, 1], [0, 1, 0]],
        alpha0=0.3,
    )


@pytest.fixture(scope="module")
def third() -> Certificate:
    return synthesize(third_order_problem())


# -- the paper's example ---------------------------------------------------------------------------
def test_paper_alpha_is_068(paper: Certificate) -> None:
    assert round(paper.alpha, 2) == 0.68
    assert paper.alpha0 == 0.5


def test_paper_a_hat_is_feasible_at_our_alpha(paper: Certificate) -> None:
    A0 = np.array([[-PAPER_A_HAT[0], 1.0], [-PAPER_A_HAT[1], 0.0]])
    for Q in paper.Q:
        assert lyap_max_eig(A0, Q, paper.alpha - 1e-3) <= 0.0


def test_our_a_hat_reaches_alpha_and_A0_is_canonical(paper: Certificate) -> None:
    assert np.array_equal(paper.A0, companion(paper.a_hat))
    assert exact_rate(paper.A0, paper.Q) == pytest.approx(paper.alpha, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 40.0), st.floats(0.0, 80.0))
def test_no_a_hat_beats_alpha(paper: Certificate, a1: float, a2: float) -> None:
    # (34) maximises α: no canonical A0 may decay faster in every ‖·‖_qj.
    assert exact_rate(companion([a1, a2]), paper.Q) <= paper.alpha * (1 + 1e-5)


def test_paper_ellipsoids_satisfy_33_by_eigenvalues(paper: Certificate) -> None:
    f = np.array([-1.0, 1.0 / 12.0])
    c0 = np.array([1.0, 0.0])
    for x, rho, Q in zip(paper.directions, paper.rho, paper.Q, strict=True):
        assert np.all(np.linalg.eigvalsh(Q) > 0)
        assert f @ Q @ f <= 1.0 + 1e-12
        assert c0 @ Q @ c0 <= (1.2 / 1.2) ** 2 + 1e-12
        block = np.block([[np.array([[rho]]), x[None]], [x[:, None], Q]])
        assert np.linalg.eigvalsh(block).min() >= -1e-9 * rho
        for kh in (4.0, 12.0):  # (37): Ac = [[-12, 1], [-kh + k kh, 0]]
            Ac = np.array([[-12.0, 1.0], [-kh - 1.2 * kh, 0.0]])
            assert lyap_max_eig(Ac, Q, 0.5) <= 1e-8 * np.linalg.norm(Ac @ Q, 2)


def test_rho_is_tight_schur_complement(paper: Certificate) -> None:
    for x, rho, Q in zip(paper.directions, paper.rho, paper.Q, strict=True):
        assert rho == pytest.approx(float(x @ np.linalg.solve(Q, x)), rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 1.0))
def test_rho_is_optimal_among_feasible_mixtures(paper: Certificate, lam: float) -> None:
    # (33) is convex, so every convex combination of the Q_j is feasible; none may widen Ω
    # along x_j beyond the optimum.
    Qmix = lam * paper.Q[0] + (1 - lam) * paper.Q[1]
    for x, rho in zip(paper.directions, paper.rho, strict=True):
        assert float(x @ np.linalg.solve(Qmix, x)) >= rho * (1 - 1e-7)


def test_alpha_at_least_alpha0(paper: Certificate, third: Certificate) -> None:
    # Any closed-loop vertex polynomial is feasible in (34) at rate α0, so α* >= α0.
    assert paper.alpha >= paper.alpha0
    assert third.alpha >= third.alpha0


def test_keywords_equal_problem(paper: Certificate) -> None:
    p = paper_problem()
    cert = synthesize(plant=p.plant, spec=p.spec, k=p.k, directions=p.directions, alpha0=p.alpha0)
    assert cert.alpha == pytest.approx(paper.alpha, rel=1e-9)
    for Q1, Q2 in zip(cert.Q, paper.Q, strict=True):
        np.testing.assert_allclose(Q1, Q2, rtol=1e-9)


def test_shipped_certificate_matches_fresh_synthesis(paper: Certificate) -> None:
    shipped = Certificate.load(SHIPPED)
    assert shipped.alpha == pytest.approx(paper.alpha, abs=1e-7)
    np.testing.assert_allclose(shipped.a_hat, paper.a_hat, atol=1e-3)
    np.testing.assert_allclose(shipped.rho, paper.rho, rtol=1e-6)
    for Qs, Qf in zip(shipped.Q, paper.Q, strict=True):
        np.testing.assert_allclose(Qs, Qf, rtol=1e-6, atol=1e-9)
    assert shipped.plant.same_polytope(paper.plant)
    np.testing.assert_array_equal(shipped.spec.F, paper.spec.F)
    assert (shipped.k, shipped.u_max, shipped.alpha0) == (paper.k, paper.u_max, paper.alpha0)
    assert json.loads(SHIPPED.read_text())["schema"] == "safe-exo/certificate"


# -- a third-order box plant -----------------------------------------------------------------------
def test_third_order_box_plant(third: Certificate) -> None:
    third.check()
    assert third.plant.n_vertices == 16
    F = np.array([[0.0, 0.5, 0.0], [0.0, 0.0, 0.2]])
    corners = list(itertools.product((6, 7), (11, 12), (5, 6), (5, 7)))
    for x, rho, Q in zip(third.directions, third.rho, third.Q, strict=True):
        assert np.all(np.diag(F @ Q @ F.T) <= 1 + 1e-12)
        assert Q[0, 0] <= (1.0 / 0.5) ** 2 + 1e-12
        assert rho == pytest.approx(float(x @ np.linalg.solve(Q, x)), rel=1e-9)
        for a1, a2, a3, b3 in corners:
            Ac = companion([a1, a2, a3 + 0.5 * b3])  # a - k b with k = -0.5
            assert lyap_max_eig(Ac, Q, 0.3) <= 1e-8 * np.linalg.norm(Ac @ Q, 2)
        assert lyap_max_eig(companion(third.a_hat), Q, third.alpha) <= 1e-9 * np.linalg.norm(
            third.A0 @ Q, 2
        )


# -- infeasibility, with reasons -------------------------------------------------------------------
def test_slow_vertex_pole_is_named() -> None:
    with pytest.raises(InfeasibleSynthesisError) as err:
        synthesize(paper_problem(), alpha0=2.0)
    msg = str(err.value)
    slow = np.roots([1.0, 12.0, 2.2 * 4.0]).real.max()  # kh = 4: s² + 12 s + 2.2 kh
    assert "vertex 0" in msg and "a = [12.0, 4.0]" in msg and "b = [0.0, 4.0]" in msg
    assert f"pole at {slow:.6g}," in msg and "alpha0 = 2" in msg
    assert f"lower alpha0 below {-slow:.6g}" in msg


def test_unstable_backup_gain_is_named() -> None:
    root = np.roots([1.0, 12.0, -9.0 * 4.0]).max()  # kh = 4: s² + 12 s + kh (1 - k), k = 10
    with pytest.raises(InfeasibleSynthesisError) as err:
        synthesize(paper_problem(), k=10.0)
    msg = str(err.value)
    assert f"k = 10 has a pole at {root:.6g}" in msg and "unstable there: change k" in msg


def test_no_common_lyapunov_function() -> None:
    # s² + 0.2 s + 1 and s² + 0.2 s + 100: each decays at rate 0.1, but A1 A2 has negative real
    # eigenvalues, so by Shorten & Narendra (2003) no common quadratic Lyapunov function exists.
    A1, A2 = companion([0.2, 1.0]), companion([0.2, 100.0])
    assert np.any(np.linalg.eigvals(A1 @ A2).real < 0)
    plant = UncertainPlant.from_vertices([((0.2, 0.0), (0.0, 1.0)), ((0.2, 99.0), (0.0, 1.0))])
    with pytest.raises(InfeasibleSynthesisError) as err:
        synthesize(
            plant=plant,
            spec=SafetySpec(F=np.zeros((0, 2)), u_max=1.0),
            k=-1.0,
            directions=[[1.0, 0.0]],
            alpha0=0.01,
        )
    msg = str(err.value)
    assert "no common solution" in msg and "2 closed-loop vertices" in msg
    assert "alpha0 = 0.01" in msg and "not even a rate of 0" in msg


def test_badly_scaled_constraints() -> None:
    with pytest.raises(InfeasibleSynthesisError, match=r"rows F\[0\].*rescale"):
        synthesize(paper_problem(), spec=SafetySpec(F=[[1e5, 0.0]], u_max=1.2))


def test_estimator_that_cannot_decay_is_refused() -> None:
    # Backup loop s² + 1 (undamped) with α0 = 0: the ellipsoids are circles, no A0 decays.
    plant = UncertainPlant.from_vertices([((0.0, 2.0), (0.0, 1.0))])
    with pytest.raises(InfeasibleSynthesisError, match="numerically zero"):
        synthesize(
            plant=plant,
            spec=SafetySpec(F=np.zeros((0, 2)), u_max=1.0),
            k=1.0,
            directions=[[1.0, 0.0]],
            alpha0=0.0,
        )


def test_first_order_plant_is_refused() -> None:
    plant = UncertainPlant.from_intervals([[1.0, 2.0]], [[1.0, 1.0]])
    with pytest.raises(InfeasibleSynthesisError, match=r"order 1.*unbounded"):
        synthesize(
            plant=plant,
            spec=SafetySpec(F=[[1.0]], u_max=1.0),
            k=-1.0,
            directions=[1.0],
            alpha0=0.1,
        )


def test_zero_constraint_row() -> None:
    spec = SafetySpec(F=[[-1.0, 1 / 12], [0.0, 0.0]], u_max=1.2)
    with pytest.raises(PlantSpecError, match=r"F\[1\] = \[0.0, 0.0\] is all zeros"):
        synthesize(paper_problem(), spec=spec)


def test_synthesize_needs_a_problem() -> None:
    with pytest.raises(TypeError, match="missing: plant, spec, k, directions, alpha0"):
        synthesize()
    with pytest.raises(TypeError, match="missing: directions"):
        p = paper_problem()
        synthesize(plant=p.plant, spec=p.spec, k=p.k, alpha0=0.5)


# -- bad inputs through the public API -------------------------------------------------------------
@pytest.mark.parametrize(
    ("build", "pattern"),
    [
        (lambda: UncertainPlant.from_intervals([[1, np.inf], [1, 2]], [[0, 0], [1, 1]]), "finite"),
        (
            lambda: UncertainPlant.from_intervals([[2, 1], [1, 2]], [[0, 0], [1, 1]]),
            r"a_bounds\[0\] has lower bound 2.0 above upper bound 1.0",
        ),
        (
            lambda: UncertainPlant.from_intervals([[1, 2]], [[0, 0], [1, 1]]),
            "a_bounds has 1 intervals but b_bounds has 2",
        ),
        (
            lambda: UncertainPlant.from_intervals([[1, 2], [1, 2]], [[0, 0], [-1, 1]]),
            "numerator can be zero",
        ),
        (lambda: UncertainPlant.from_vertices([((12, 4), (0, 0))]), "numerator at vertex 0"),
        (lambda: UncertainPlant.from_vertices([((12, 4), (0, 4)), ((12,), (0,))]), "same length n"),
        (lambda: synthesize(paper_problem(), k=0.0), "backup gain k must be finite and non-zero"),
        (lambda: synthesize(paper_problem(), k=float("nan")), "backup gain k"),
        (lambda: synthesize(paper_problem(), alpha0=-0.1), "alpha0 must be finite and >= 0"),
        (
            lambda: synthesize(paper_problem(), directions=[[1.0, 0.0, 0.0]]),
            r"directions must be a list of vectors of length n = 2",
        ),
        (lambda: synthesize(paper_problem(), directions=[[0.0, 0.0]]), "non-zero"),
        (
            lambda: synthesize(paper_problem(), spec=SafetySpec(F=[[1.0, 0.0, 0.0]], u_max=1.0)),
            "F must have n = 2 columns",
        ),
        (lambda: SafetySpec(F=[[1.0, 0.0]], u_max=0.0), "u_max must be finite and > 0"),
        (lambda: exo_plant((12.0, 4.0)), "kh_range must satisfy 0 < lo <= hi"),
    ],
)
def test_bad_inputs(build, pattern: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(PlantSpecError, match=pattern) as err:
        build()
    assert isinstance(err.value, ShieldError) and isinstance(err.value, ValueError)


def test_problem_must_be_a_synthesis_problem() -> None:
    with pytest.raises(TypeError, match="SynthesisProblem, got dict"):
        synthesize({"plant": None})  # type: ignore[arg-type]
