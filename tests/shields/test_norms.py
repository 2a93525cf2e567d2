"""Tests of shields.norms: the quadratic norm (15) and the composite norm (19)-(21).

Independent references: a cvxpy SDP (Clarabel) for the composite norm, constructed points
whose optimum is known in closed form (``x = Σ_S θ_j Q_j v`` with ``vᵀ Q_j v`` tied at 1 on the
support ``S`` and smaller elsewhere has ``‖x‖_c = 1``, ``γ* = θ``), and ``numpy.linalg.inv``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, reject, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shields.errors import CertificateError, InvalidStateError
from shields.norms import CompositeNorm, quadratic_norm
from tests.oracles import sdp_oracle

PROPS = settings(max_examples=40, deadline=None)


def random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T / n + rng.uniform(0.1, 1.0) * np.eye(n)


@st.composite
def ellipsoids(
    draw: st.DrawFn, min_n: int = 2, min_N: int = 1, max_N: int = 4, max_n: int = 4
) -> list:
    """1-4 SPD matrices of size 2-4 with condition number below about 100."""
    n = draw(st.integers(min_n, max_n))
    N = draw(st.integers(min_N, max_N))
    A = draw(arrays(np.float64, (N, n, n), elements=st.floats(-1.0, 1.0)))
    c = draw(arrays(np.float64, (N,), elements=st.floats(0.05, 1.0)))
    return [A[j] @ A[j].T + c[j] * np.eye(n) for j in range(N)]


def reals(lo: float = -10.0, hi: float = 10.0) -> st.SearchStrategy:
    """Floats in [lo, hi] whose squares neither underflow nor lose precision (or exactly 0)."""
    return st.floats(lo, hi).map(lambda t: 0.0 if abs(t) < 1e-100 else t)


def vectors(n: int, lo: float = -10.0, hi: float = 10.0) -> st.SearchStrategy:
    return arrays(np.float64, (n,), elements=reals(lo, hi))


def sdp_norm(Q: list[np.ndarray], x: np.ndarray) -> float:
    """‖x‖_c from the SDP oracle of :mod:`tests.oracles`."""
    return sdp_oracle(Q)(np.asarray(x, dtype=float))


def tied_point(Q: list[np.ndarray], v: np.ndarray, theta: np.ndarray) -> tuple[list, np.ndarray]:
    """Rescale ``Q`` so that ``vᵀ Q_j v = 1`` on the support of ``theta`` and ``< 1`` off it.

    Then ``x = Σ θ_j Q_j v`` has ``z = Q(θ)⁻¹ x = v``, which meets the KKT conditions, so
    ``‖x‖_c = 1`` and ``θ`` is an optimal weight vector.
    """
    support = theta > 0
    off = np.linspace(0.4, 0.9, len(Q))
    target = np.where(support, 1.0, off)
    Qs = [Qj * (c / float(v @ Qj @ v)) for Qj, c in zip(Q, target, strict=True)]
    return Qs, sum(th * Qj @ v for th, Qj in zip(theta, Qs, strict=True))


# ------------------------------------------------------------------------ SDP oracle
CASES = [(n, N) for n in (2, 3, 4) for N in (1, 2, 3, 4)]


@pytest.mark.parametrize(("n", "N"), CASES)
def test_agrees_with_sdp_oracle(n: int, N: int) -> None:
    rng = np.random.default_rng(100 * n + N)
    Q = [random_spd(rng, n) for _ in range(N)]
    points = [rng.normal(size=n) * s for s in (1.0, 1e-3, 50.0)]
    # a vertex optimum: x = Q_j v where j alone maximises vᵀ Q_j v
    v = rng.normal(size=n)
    points.append(Q[int(np.argmax([v @ Qj @ v for Qj in Q]))] @ v)
    norm = CompositeNorm(Q)
    for x in points:
        ref = sdp_norm(Q, x)
        assert abs(norm(x) - ref) <= 1e-9 * ref


@pytest.mark.parametrize(("n", "N", "support"), [(2, 3, 2), (3, 3, 2), (3, 4, 3), (4, 4, 2)])
def test_face_optimum_agrees_with_sdp_and_closed_form(n: int, N: int, support: int) -> None:
    rng = np.random.default_rng(7 * n + N + support)
    theta = np.zeros(N)
    theta[:support] = rng.uniform(0.2, 1.0, size=support)
    theta /= theta.sum()
    Q, x = tied_point([random_spd(rng, n) for _ in range(N)], rng.normal(size=n), theta)
    norm = CompositeNorm(Q)
    assert abs(sdp_norm(Q, x) - 1.0) <= 1e-9
    assert abs(norm(x) - 1.0) <= 1e-12
    np.testing.assert_allclose(norm.weights(x), theta, atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(Q=ellipsoids(max_n=3, min_N=3, max_N=4), data=st.data())
def test_three_or_four_ellipsoids_agree_with_sdp_oracle(Q: list, data: st.DataObject) -> None:
    n = Q[0].shape[0]
    X = data.draw(arrays(np.float64, (3, n), elements=st.floats(-1.0, 1.0)))
    assume(np.all(np.abs(X).max(axis=1) > 1e-3))
    oracle = sdp_oracle(Q)
    for method in ("auto", "general"):
        got = CompositeNorm(Q, method=method)(X)
        for x, g in zip(X, got, strict=True):
            try:
                ref = oracle(x)
            except RuntimeError:  # the SDP solver gave up (e.g. on 1e-128 entries): no oracle
                reject()
            assert abs(g - ref) <= 1e-9 * ref


# ------------------------------------------------------------------------ one path, any batch
@settings(max_examples=30, deadline=None)
@given(Q=ellipsoids(max_n=3, max_N=4), method=st.sampled_from(["auto", "general"]), data=st.data())
def test_rows_one_at_a_time_equal_the_batch(Q: list, method: str, data: st.DataObject) -> None:
    """The float path (few rows) and the numpy-column path (many rows) are the same lane
    functions, so they agree bit for bit; ``general`` sends most rows through the face
    search, in columns when many are left and in floats when few are."""
    norm = CompositeNorm(Q, method=method)
    m = 3 * norm.scalar_rows + 1
    X = data.draw(arrays(np.float64, (m, norm.n), elements=reals()))
    batch = norm.squared(X)
    assert len(X) >= norm.scalar_rows  # the column path
    np.testing.assert_array_equal([norm.squared(x) for x in X], batch)
    out = np.empty(m)
    np.testing.assert_array_equal(norm.into(X, out), np.sqrt(batch))
    for i in range(0, m, 7):  # a batch of one through into, in floats
        np.testing.assert_array_equal(norm.into(X[i : i + 1], out[:1]), np.sqrt(batch[i]))
    np.testing.assert_array_equal(norm.weights(X[:1]), norm.weights(X)[:1])


@PROPS
@given(Q=ellipsoids(max_N=4), data=st.data())
def test_value_is_certified_by_weak_duality(Q: list, data: st.DataObject) -> None:
    """The value is ``f(γ)`` at the returned feasible ``γ`` (an upper bound of ‖x‖_c²) and
    within the duality gap 1e-12 of the lower bound ``2 vᵀx - max_j vᵀ Q_j v`` at
    ``v = Q(γ)⁻¹ x``, both computed here with ``numpy.linalg``."""
    X = data.draw(arrays(np.float64, (8, Q[0].shape[0]), elements=reals(-1.0, 1.0)))
    norm = CompositeNorm(Q)
    f, gam = norm.squared(X), norm.weights(X)
    assert np.all(gam >= 0.0)
    np.testing.assert_allclose(gam.sum(axis=1), 1.0, rtol=1e-14)
    for x, fx, g in zip(X, f, gam, strict=True):
        v = np.linalg.solve(sum(gj * Qj for gj, Qj in zip(g, Q, strict=True)), x)
        upper = x @ v
        lower = 2.0 * v @ x - max(v @ Qj @ v for Qj in Q)
        assert abs(fx - upper) <= 1e-12 * upper + 1e-300
        assert lower <= fx * (1 + 1e-12) + 1e-300
        assert fx - lower <= 1e-11 * fx + 1e-300


# ------------------------------------------------------------------------ closed-form optima
@PROPS
@given(Q=ellipsoids(min_N=2), data=st.data())
def test_constructed_optimum_is_exact(Q: list, data: st.DataObject) -> None:
    n, N = Q[0].shape[0], len(Q)
    v = data.draw(vectors(n, -1.0, 1.0))
    assume(np.linalg.norm(v) > 0.1)
    s = data.draw(st.integers(1, min(N, n)))
    theta = np.zeros(N)
    theta[:s] = data.draw(arrays(np.float64, (s,), elements=st.floats(0.1, 1.0)))
    theta /= theta.sum()
    Qs, x = tied_point(Q, v, theta)
    norm = CompositeNorm(Qs)
    assert abs(norm(x) - 1.0) <= 1e-12
    assert abs(norm.squared(x) - 1.0) <= 2e-12
    W = np.stack([Qj @ v for Qj in Qs[:s]], axis=1)
    unique = np.linalg.cond(W) < 1e4  # γ* is unique when the Q_j v of the support are independent
    # Otherwise γ is fixed only up to moves that change Q(γ)v by at most the spread of the
    # support's Q_j v, and the gradient Q(γ)⁻¹x by about as much.
    spread = 0.0 if unique else float(np.ptp(W, axis=1).max())
    atol = 1e-8 * np.abs(v).max() + spread
    np.testing.assert_allclose(norm.gradient(x), v, rtol=1e-8, atol=atol)
    if unique:
        np.testing.assert_allclose(norm.weights(x), theta, atol=1e-7)


# ------------------------------------------------------------------------ norm properties
@PROPS
@given(Q=ellipsoids(), data=st.data())
def test_homogeneity(Q: list, data: st.DataObject) -> None:
    n = Q[0].shape[0]
    x = data.draw(vectors(n))
    # |λ| ≥ 1e-40 (or 0) keeps λx inside the documented range |x| ≳ 1e-150, where ‖x‖_c²
    # is still a normal float.
    lam = data.draw(st.floats(-1e3, 1e3).map(lambda t: 0.0 if abs(t) < 1e-40 else t))
    norm = CompositeNorm(Q)
    assert abs(norm(lam * x) - abs(lam) * norm(x)) <= 1e-12 * abs(lam) * norm(x) + 1e-300


@PROPS
@given(Q=ellipsoids(), data=st.data())
def test_triangle_inequality(Q: list, data: st.DataObject) -> None:
    n = Q[0].shape[0]
    x, y = data.draw(vectors(n)), data.draw(vectors(n))
    norm = CompositeNorm(Q)
    assert norm(x + y) <= (norm(x) + norm(y)) * (1 + 1e-12)


@PROPS
@given(Q=ellipsoids(), data=st.data())
def test_each_ellipsoid_lies_inside_the_composite_ball(Q: list, data: st.DataObject) -> None:
    x = data.draw(vectors(Q[0].shape[0]))
    norm = CompositeNorm(Q)
    for Qj in Q:
        assert norm(x) <= quadratic_norm(x, Qj) * (1 + 1e-12)


@PROPS
@given(Q=ellipsoids(max_N=1), data=st.data())
def test_one_ellipsoid_is_the_quadratic_norm(Q: list, data: st.DataObject) -> None:
    X = data.draw(arrays(np.float64, (5, Q[0].shape[0]), elements=reals()))
    ref = np.sqrt(np.einsum("mi,ij,mj->m", X, np.linalg.inv(Q[0]), X))
    np.testing.assert_allclose(quadratic_norm(X, Q[0]), ref, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(CompositeNorm(Q)(X), ref, rtol=1e-12, atol=1e-300)


@PROPS
@given(Q=ellipsoids(), data=st.data())
def test_kkt_conditions_hold_at_the_returned_weights(Q: list, data: st.DataObject) -> None:
    x = data.draw(vectors(Q[0].shape[0]))
    assume(np.abs(x).max() > 1e-6)
    norm = CompositeNorm(Q)
    gam = norm.weights(x)
    assert np.all(gam >= 0.0) and abs(gam.sum() - 1.0) <= 1e-12
    z = np.linalg.solve(sum(g * Qj for g, Qj in zip(gam, Q, strict=True)), x)
    f = norm.squared(x)
    assert abs(x @ z - f) <= 1e-12 * f  # the weights reproduce the value (19)
    q = np.array([z @ Qj @ z for Qj in Q])
    assert np.all(q <= f * (1 + 1e-10))
    assert np.all(np.abs(q[gam > 1e-6] - f) <= 1e-9 * f)


@PROPS
@given(Q=ellipsoids(), data=st.data())
def test_dual_pairing_and_gradient(Q: list, data: st.DataObject) -> None:
    n = Q[0].shape[0]
    x, v = data.draw(vectors(n)), data.draw(vectors(n))
    assume(np.abs(x).max() > 1e-3)
    norm = CompositeNorm(Q)
    nx = norm(x)
    assert v @ x <= nx * norm.dual(v) * (1 + 1e-12) + 1e-12 * np.abs(v) @ np.abs(x)
    grad = norm.gradient(x)
    assert abs(norm.dual(grad) - 1.0) <= 1e-10
    assert abs(grad @ x - nx) <= 1e-10 * nx
    h = 1e-6 * np.abs(x).max()
    fd = np.array([(norm(x + h * e) - norm(x - h * e)) / (2 * h) for e in np.eye(n)])
    np.testing.assert_allclose(grad, fd, atol=1e-5 * np.abs(grad).max())


@PROPS
@given(Q=ellipsoids(min_N=2), data=st.data())
def test_fast_paths_match_the_general_method(Q: list, data: st.DataObject) -> None:
    fast, slow = CompositeNorm(Q), CompositeNorm(Q, method="general")
    r = fast.scalar_rows
    X = data.draw(arrays(np.float64, (r + 1, Q[0].shape[0]), elements=reals()))
    np.testing.assert_allclose(fast(X), slow(X), rtol=1e-12, atol=1e-300)
    out = np.empty(len(X))
    for m in (1, 2, r - 1, r, r + 1):  # both sides of the switch in `into`
        np.testing.assert_allclose(fast.into(X[:m], out[:m]), slow(X[:m]), rtol=1e-12)


# ------------------------------------------------------------------------ special cases
def test_three_symmetric_ellipsoids_share_the_weight() -> None:
    norm = CompositeNorm(
        [np.diag([4.0, 0.3, 0.3]), np.diag([0.3, 4.0, 0.3]), np.diag([0.3, 0.3, 4.0])]
    )
    assert norm.weights([1.0, 1.0, 1.0]) == pytest.approx([1 / 3, 1 / 3, 1 / 3], abs=1e-12)


def test_dual_is_the_support_function_of_the_ball() -> None:
    rng = np.random.default_rng(3)
    Q = [random_spd(rng, 3) for _ in range(3)]
    norm = CompositeNorm(Q)
    for v in rng.normal(size=(5, 3)):
        # the maximiser of vᵀx over ellipsoid j is Q_j v / sqrt(vᵀ Q_j v), on that boundary
        tips = [Qj @ v / np.sqrt(v @ Qj @ v) for Qj in Q]
        assert norm.dual(v) == pytest.approx(max(v @ t for t in tips), rel=1e-13)
        assert max(norm(tips)) <= 1 + 1e-12


def test_contained_and_duplicate_ellipsoids() -> None:
    Q1 = np.array([[2.0, 0.5], [0.5, 1.0]])
    x = np.array([[0.3, -1.2], [4.0, 0.1]])
    inner = CompositeNorm([0.5 * Q1, Q1])  # the first ellipsoid lies inside the second
    np.testing.assert_allclose(inner(x), quadratic_norm(x, Q1), rtol=1e-14)
    np.testing.assert_array_equal(inner.weights(x), [[0.0, 1.0], [0.0, 1.0]])
    dup = CompositeNorm([Q1, Q1, Q1])
    np.testing.assert_allclose(dup(x), quadratic_norm(x, Q1), rtol=1e-14)
    np.testing.assert_allclose(dup.weights(x).sum(axis=1), 1.0)


def test_pair_with_unit_generalised_eigenvalue() -> None:
    # λ = (1, 4, 1/4): the first coordinate does not depend on γ
    Q1, Q2 = np.eye(3), np.diag([1.0, 4.0, 0.25])
    norm = CompositeNorm([Q1, Q2])
    rng = np.random.default_rng(11)
    X = np.vstack([rng.normal(size=(3, 3)), [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])
    for x in X:
        assert abs(norm(x) - sdp_norm([Q1, Q2], x)) <= 1e-9 * norm(x)
    # along e1 both ellipsoids give 1; along e2 (e3) the second (first) is optimal
    np.testing.assert_allclose(norm(X[3:]), [1.0, 0.5, 1.0], rtol=1e-14)
    np.testing.assert_allclose(norm.weights(X[4:]), [[0.0, 1.0], [1.0, 0.0]], atol=1e-14)


@pytest.mark.parametrize("N", [1, 2, 3])
def test_zero_and_batch_shapes(N: int) -> None:
    rng = np.random.default_rng(N)
    norm = CompositeNorm([random_spd(rng, 2) for _ in range(N)])
    assert norm(np.zeros(2)) == 0.0
    np.testing.assert_array_equal(norm.gradient(np.zeros(2)), [0.0, 0.0])
    assert norm.weights(np.zeros(2)).sum() == pytest.approx(1.0)
    single = norm(np.array([1.0, 2.0]))
    assert isinstance(single, float) and np.ndim(single) == 0
    X = rng.normal(size=(3, 4, 2))
    assert norm(X).shape == (3, 4)
    assert norm.weights(X).shape == (3, 4, N)
    assert norm.gradient(X).shape == (3, 4, 2)
    assert norm.dual(X).shape == (3, 4)
    assert norm(np.empty((0, 2))).shape == (0,)
    np.testing.assert_allclose(norm(X)[1, 2], norm(X[1, 2]), rtol=1e-15)


def test_q_is_a_read_only_symmetrised_copy() -> None:
    Q = np.array([[2.0, 1.0], [1.0 + 1e-12, 3.0]])
    norm = CompositeNorm([Q])
    np.testing.assert_array_equal(norm.Q[0], norm.Q[0].T)
    with pytest.raises(ValueError, match="read-only"):
        norm.Q[0][0, 0] = 5.0
    Q[0, 0] = 100.0
    assert norm.Q[0][0, 0] == 2.0
    assert (norm.n, norm.n_ellipsoids) == (2, 1)


# ------------------------------------------------------------------------ errors
GOOD = np.array([[2.0, 0.5], [0.5, 1.0]])


@pytest.mark.parametrize(
    ("Q", "match"),
    [
        ([GOOD, np.array([[1.0, 0.2], [0.0, 1.0]])], r"Q\[1\] must be symmetric"),
        ([GOOD, np.array([[1.0, 2.0], [2.0, 1.0]])], r"Q\[1\] must be positive definite.*-1"),
        ([np.diag([1.0, 0.0])], r"Q\[0\] must be positive definite.*from 0 to 1"),
        ([np.diag([1.0, 1e-14])], r"Q\[0\] must be positive definite \(condition number"),
        ([GOOD, np.eye(3)], r"Q\[1\] has shape \(3, 3\) but Q\[0\] has shape \(2, 2\)"),
        ([np.ones((2, 3))], r"Q\[0\] must be a square \(n, n\) matrix, got shape \(2, 3\)"),
        ([np.ones((2, 2, 2))], r"Q\[0\] must be a square"),
        ([GOOD, np.array([[1.0, np.nan], [np.nan, 1.0]])], r"Q\[1\] must be finite"),
        ([np.array([[np.inf, 0.0], [0.0, 1.0]])], r"Q\[0\] must be finite"),
        ([], r"at least one"),
        (GOOD, r"one 2-D array of shape \(2, 2\)"),
        ([[["a", "b"], ["c", "d"]]], r"Q\[0\] must be a numeric"),
        (3.0, r"Q must be a sequence"),
    ],
)
def test_bad_matrices_raise(Q: object, match: str) -> None:
    with pytest.raises(CertificateError, match=match):
        CompositeNorm(Q)  # type: ignore[arg-type]


def test_bad_method_and_quadratic_norm_matrix_raise() -> None:
    with pytest.raises(CertificateError, match="method must be 'auto' or 'general'"):
        CompositeNorm([GOOD], method="fast")  # type: ignore[arg-type]
    with pytest.raises(CertificateError, match=r"Q must be positive definite"):
        quadratic_norm([1.0, 1.0], -GOOD)


@pytest.mark.parametrize("N", [1, 2, 3])
def test_bad_states_raise(N: int) -> None:
    norm = CompositeNorm([GOOD, np.diag([3.0, 0.2]), np.diag([0.4, 3.0])][:N])
    with pytest.raises(InvalidStateError, match=r"X must have shape \(\.\.\., 2\).*\(3,\)"):
        norm(np.ones(3))
    with pytest.raises(InvalidStateError, match="X must have shape"):
        norm(1.0)
    with pytest.raises(InvalidStateError, match="X must be finite"):
        norm([[1.0, np.nan]])
    with pytest.raises(InvalidStateError, match="X must be finite"):
        norm.gradient([np.inf, 1.0])
    with pytest.raises(InvalidStateError, match="X must have shape"):
        quadratic_norm(np.ones((4, 3)), GOOD)
    out = np.empty(2)
    with pytest.raises(InvalidStateError, match=r"out of shape \(m,\).*out \(3,\)"):
        norm.into(np.ones((2, 2)), np.empty(3))
    with pytest.raises(InvalidStateError, match=r"X of shape \(m, 2\)"):
        norm.into(np.ones((2, 3)), out)
    for m in (2, 40):  # the scalar and the vectorised branch
        X = np.ones((m, 2))
        X[-1, 0] = np.nan
        with pytest.raises(InvalidStateError, match="X must be finite"):
            norm.into(X, np.empty(m))


@PROPS
@given(Q=ellipsoids(max_N=4), data=st.data())
def test_largest_is_the_largest_norm_of_the_rows(Q: list, data: st.DataObject) -> None:
    """Bounds first, few exact norms: the same maximum as evaluating every row."""
    n = Q[0].shape[0]
    m = data.draw(st.integers(1, 20))
    X = np.array([data.draw(vectors(n)) for _ in range(m)])
    # rows close to one another, as the shield's vertex estimates are
    X = X[:1] + data.draw(st.floats(0.0, 0.3)) * X
    norm = CompositeNorm(Q)
    expected = float(np.max(norm(X)))
    # a norm below sqrt(tiny) ~ 1.5e-154 squares to a subnormal (or 0): known only to that
    tol = math.sqrt(np.finfo(float).tiny)
    assert norm.largest(X) == pytest.approx(expected, rel=1e-12, abs=tol)


def test_largest_refuses_bad_input() -> None:
    norm = CompositeNorm([np.eye(2), np.diag([4.0, 0.25])])
    with pytest.raises(InvalidStateError, match="shape"):
        norm.largest(np.zeros((0, 2)))
    with pytest.raises(InvalidStateError, match="finite"):
        norm.largest(np.array([[1.0, np.nan]]))
