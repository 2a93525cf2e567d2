"""Tests of shields.lanes and shields.lane_algebra: the same arithmetic on Python floats and
on numpy columns.

References: ``numpy.linalg`` for the small dense linear algebra, and each function applied to
floats row by row against the same function applied to columns (bit for bit).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shields import lane_algebra, lanes

PROPS = settings(max_examples=40, deadline=None)


@st.composite
def spd_and_vectors(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """An SPD matrix (n = 1..5, condition below about 1e3) and 6 vectors."""
    n = draw(st.integers(1, 5))
    A = draw(arrays(np.float64, (n, n), elements=st.floats(-1.0, 1.0)))
    c = draw(st.floats(0.01, 1.0))
    B = draw(arrays(np.float64, (6, n), elements=st.floats(-10.0, 10.0)))
    return A @ A.T + c * np.eye(n), B


def _lower(M: np.ndarray) -> list[list[float]]:
    return [M[i, : i + 1].tolist() for i in range(M.shape[0])]


@PROPS
@given(case=spd_and_vectors())
def test_cholesky_and_triangular_solves_match_numpy(case: tuple[np.ndarray, np.ndarray]) -> None:
    M, B = case
    L = lane_algebra.cholesky(_lower(M))
    ref = np.linalg.cholesky(M)
    for i, row in enumerate(L):
        np.testing.assert_allclose(row, ref[i, : i + 1], rtol=1e-12, atol=1e-14)
    for b in B:
        y = lane_algebra.forward(L, b.tolist())
        np.testing.assert_allclose(y, np.linalg.solve(ref, b), rtol=1e-9, atol=1e-9)
        z = lane_algebra.backward(L, y)
        np.testing.assert_allclose(z, np.linalg.solve(M, b), rtol=1e-8, atol=1e-8)


@PROPS
@given(case=spd_and_vectors())
def test_floats_and_columns_agree_bit_for_bit(case: tuple[np.ndarray, np.ndarray]) -> None:
    M, B = case
    n, Ml = M.shape[0], M.tolist()

    def pipeline(x: list) -> list:
        # A matrix whose entries are lanes: M scaled by 1 + x_0² (positive definite)
        s = 1.0 + x[0] * x[0]
        L = lane_algebra.cholesky([[Ml[i][k] * s for k in range(i + 1)] for i in range(n)])
        z = lane_algebra.backward(L, lane_algebra.forward(L, x))
        q = lane_algebra.dot(lane_algebra.packed(M).tolist(), lane_algebra.pairs(z))
        return [
            *z,
            q,
            lanes.sqrt_positive(q),
            lanes.clip01(z[0]),
            lanes.where(q > 1, q, 0.5),
        ]

    columns = pipeline(lanes.columns(B))
    for i, x in enumerate(B.tolist()):
        one = pipeline(x)
        assert all(isinstance(v, float) for v in one)
        assert one == [float(c[i]) for c in columns]


@PROPS
@given(case=spd_and_vectors())
def test_packed_pairs_give_the_quadratic_form(case: tuple[np.ndarray, np.ndarray]) -> None:
    M, B = case
    coef = lane_algebra.packed(M).tolist()
    for v in B:
        q = lane_algebra.dot(coef, lane_algebra.pairs(v.tolist()))
        # (+ TINY: a form that underflows to a subnormal float keeps fewer than 52 bits)
        tol = 1e-12 * np.abs(M).max() * v @ v + lanes.TINY
        assert q == pytest.approx(v @ M @ v, rel=1e-12, abs=tol)
        assert lane_algebra.matvec(M.tolist(), v.tolist()) == pytest.approx(
            M @ v, rel=1e-12, abs=1e-12
        )


def test_helpers_on_floats_and_arrays() -> None:
    a = np.array([-1.0, 0.0, 0.5, 2.0])
    assert lanes.where(True, 1.0, 2.0) == 1.0 and lanes.where(False, 1, 2) == 2
    np.testing.assert_array_equal(lanes.where(a > 0, a, -a), np.abs(a))
    assert [lanes.clip01(v) for v in a.tolist()] == lanes.clip01(a).tolist() == [0.0, 0.0, 0.5, 1]
    assert lanes.positive(0.0) == lanes.TINY and lanes.positive(3.0) == 3.0
    np.testing.assert_array_equal(lanes.positive(a), [lanes.TINY, lanes.TINY, 0.5, 2.0])
    assert lanes.negate(True) is False and lanes.negate(np.array([True, False])).tolist() == [
        False,
        True,
    ]
    assert lanes.anywhere(a > 1.5) and not lanes.anywhere(a > 5.0) and lanes.anywhere(True)
    assert lanes.everywhere(a > -2.0) and not lanes.everywhere(a > 0.0)
    assert not lanes.everywhere(False)
    assert lanes.narrow(True, False, 0.5, 0.0, 1.0) == (0.5, 1.0)
    assert lanes.narrow(False, True, 0.5, 0.0, 1.0) == (0.0, 0.5)
    lo, hi = lanes.narrow(a > 0.0, a < 0.0, a, np.zeros(4), np.ones(4))
    np.testing.assert_array_equal(lo, [0.0, 0.0, 0.5, 2.0])
    np.testing.assert_array_equal(hi, [-1.0, 1.0, 1.0, 1.0])


@PROPS
@given(a=arrays(np.float64, (5,), elements=st.floats(-3.0, 3.0)))
def test_argmax_and_argmin_take_the_first_extreme(a: np.ndarray) -> None:
    assert lanes.argmax(a.tolist()) == (a.max(), int(np.argmax(a)))
    assert lanes.argmin(a.tolist()) == (a.min(), int(np.argmin(a)))
    for three in (a[:3], a[[0, 0, 1]], a[[1, 0, 0]], a[[0, 1, 0]]):  # spelled out, with ties
        assert lanes.argmax(three.tolist()) == (three.max(), int(np.argmax(three)))
        assert lanes.argmin(three.tolist()) == (three.min(), int(np.argmin(three)))
    cols = [np.array([v, -v]) for v in a.tolist()]
    best, idx = lanes.argmax(cols)
    np.testing.assert_array_equal(best, [a.max(), (-a).max()])
    np.testing.assert_array_equal(idx, [np.argmax(a), np.argmax(-a)])


def _textbook(A: np.ndarray, b: np.ndarray) -> tuple[list, list, list]:
    """Cholesky-Crout and the two triangular solves as plain loops (the summation order the
    docstrings promise), as a reference for the spelled-out short cases."""
    n = A.shape[0]
    L = [[0.0] * (i + 1) for i in range(n)]
    for i in range(n):
        for k in range(i + 1):
            s = float(A[i, k])
            for p in range(k):
                s = s - L[i][p] * L[k][p]
            L[i][k] = float(np.sqrt(max(s, lanes.TINY))) if i == k else s / L[k][k]
    y: list = []
    for i in range(n):
        s = float(b[i])
        for k in range(i):
            s = s - L[i][k] * y[k]
        y.append(s / L[i][i])
    z = [0.0] * n
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * z[k]
        z[i] = s / L[i][i]
    return L, y, z


@PROPS
@given(case=spd_and_vectors())
def test_spelled_out_cases_equal_the_plain_loops(case: tuple[np.ndarray, np.ndarray]) -> None:
    M, B = case
    ref_L, ref_y, ref_z = _textbook(M, B[0])
    L = lane_algebra.cholesky(_lower(M))
    assert L == ref_L
    assert lane_algebra.forward(L, B[0].tolist()) == ref_y
    assert lane_algebra.backward(L, ref_y) == ref_z
    for v in B.tolist():
        P = lane_algebra.packed(M).tolist()
        assert lane_algebra.matvec([P, P[::-1]], lane_algebra.pairs(v)) == [
            lane_algebra.dot(P, lane_algebra.pairs(v)),
            lane_algebra.dot(P[::-1], lane_algebra.pairs(v)),
        ]
        assert lane_algebra.matvec(M.tolist(), v) == [
            lane_algebra.dot(row, v) for row in M.tolist()
        ]
        # n + 1 and 2 n rows: the 3 x 2 and 6 x 3 cases are spelled out
        for tall in ([*M.tolist(), M.tolist()[0]], M.tolist() * 2):
            assert lane_algebra.matvec(tall, v) == [lane_algebra.dot(row, v) for row in tall]
    assert lanes.sqrt_positive(-1.0) == np.sqrt(lanes.TINY)
    assert lanes.sqrt_positive(4.0) == 2.0
    tiny = (lanes.TINY, 1.0 / np.sqrt(lanes.TINY))
    assert lanes.positive_rsqrt(-1.0, 4.0) == (*tiny, 4.0, 0.5)
    assert lanes.positive_rsqrt(4.0, 0.0) == (4.0, 0.5, *tiny)
    p, r, q, s = lanes.positive_rsqrt(np.array([-1.0, 4.0]), np.array([4.0, 0.0]))
    np.testing.assert_array_equal(p, [lanes.TINY, 4.0])
    np.testing.assert_array_equal(r, [1.0 / np.sqrt(lanes.TINY), 0.5])
    np.testing.assert_array_equal(q, [4.0, lanes.TINY])
    np.testing.assert_array_equal(s, [0.5, 1.0 / np.sqrt(lanes.TINY)])
    np.testing.assert_array_equal(
        lanes.sqrt_positive(np.array([-1.0, 4.0])), [np.sqrt(lanes.TINY), 2.0]
    )


def test_select_for_every_row_gives_the_new_lane_in_the_old_ones_kind() -> None:
    old = np.zeros(3)
    new = np.array([1.0, 2.0, 3.0])
    assert lanes.select(None, new, old) is new  # already that lane: lanes are never written to
    ints = lanes.select(None, 0, np.ones(3, dtype=np.int64))
    assert ints.dtype == np.int64 and ints.tolist() == [0, 0, 0]
    widened = lanes.select(None, np.array([True, False, True]), old)
    assert widened.dtype == np.float64 and widened.tolist() == [1.0, 0.0, 1.0]
    np.testing.assert_array_equal(lanes.select(np.array([True, False, True]), new, old), [1, 0, 3])
    assert lanes.select(None, 2.0, 1.0) == 2.0
