"""Tests of shields.triangle: the weights of a face of three ellipsoids from its dual point.

References: a constructed dual point (three ellipsoids scaled so that their boundaries meet at
a chosen ``u``, and ``x = Σ β_j Q_j u`` for chosen ``β > 0``), the function applied to numpy
columns against the same function applied to every row in Python floats (bit for bit), and
``numpy.linalg`` for the adjugate.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shields.lane_algebra import dot
from shields.lanes import TINY, columns
from shields.triangle import adjugate3, face_weights

PROPS = settings(max_examples=40, deadline=None)


def dual_point(seed: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """``(Q, u, β, x)``: three SPD matrices whose boundaries meet at ``u``, and ``x``."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=3)
    Q = []
    for _ in range(3):
        A = rng.normal(size=(3, 3))
        M = A @ A.T + 0.3 * np.eye(3)
        Q.append(M / float(u @ M @ u))
    beta = rng.uniform(0.2, 1.0, size=3)
    return Q, u, beta, sum(b * Qj @ u for b, Qj in zip(beta, Q, strict=True))


@PROPS
@given(seed=st.integers(0, 2**32 - 1))
def test_newton_recovers_the_weights_of_a_constructed_dual_point(seed: int) -> None:
    Q, u, beta, x = dual_point(seed)
    # Newton stops one step after |F| ≤ 1e-8, which lands at round-off where the boundaries
    # cross at a clear angle (most draws); the simplex search checks every result by its KKT
    # test, and tests/shields/test_simplex.py covers the stage as a whole.
    assume(np.linalg.cond(np.array([Qj @ u for Qj in Q])) < 30.0)
    QS = [Qj.tolist() for Qj in Q]
    start = u * (1.0 + 1e-3 * np.random.default_rng(seed).normal(size=3))
    got = face_weights(QS, start.tolist(), False, x.tolist())
    assert all(isinstance(b, float) for b in got)
    np.testing.assert_allclose(got, beta, rtol=0, atol=1e-10 * beta.max())
    # a row marked done is solved at its start: the weights of that point, not of u
    W = np.array([Qj @ start for Qj in Q])
    np.testing.assert_allclose(
        face_weights(QS, start.tolist(), True, x.tolist()), np.linalg.solve(W.T, x), rtol=1e-9
    )


@PROPS
@given(seed=st.integers(0, 2**32 - 1))
def test_floats_and_columns_agree_bit_for_bit(seed: int) -> None:
    Q, u, _, x = dual_point(seed)
    QS = [Qj.tolist() for Qj in Q]
    rng = np.random.default_rng(seed + 1)
    starts = u * (1.0 + 0.1 * rng.normal(size=(7, 3)))
    X = x * (1.0 + 0.1 * rng.normal(size=(7, 3)))
    done = rng.uniform(size=7) < 0.3
    cols = face_weights(QS, columns(starts), done, columns(X))
    for i in range(7):
        row = face_weights(QS, starts[i].tolist(), bool(done[i]), X[i].tolist())
        assert row == [float(c[i]) for c in cols]


@PROPS
@given(W=arrays(np.float64, (3, 3), elements=st.floats(-10.0, 10.0)))
def test_adjugate_gives_the_inverse(W: np.ndarray) -> None:
    det = np.linalg.det(W)
    C, d = adjugate3(W.tolist())
    if abs(det) > 1e-6 * max(1.0, np.abs(W).max()) ** 3:
        assert d == pytest.approx(det, rel=1e-9)
        np.testing.assert_allclose(np.array(C).T / d, np.linalg.inv(W), rtol=1e-6, atol=1e-9)
    assert d != 0.0  # guarded, so that dividing by it never raises
    # bit for bit the cross products of the other two rows, and det their dot with the first
    R = W.tolist()
    assert C == [_cross(R[1], R[2]), _cross(R[2], R[0]), _cross(R[0], R[1])]
    assert d == dot(R[0], C[0]) or d == TINY


def _cross(a: list, b: list) -> list:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
