"""Tests of shields.simplex: each stage of the active-set search on its own.

References: ``numpy.linalg.solve`` for ``f(γ) = xᵀ Q(γ)⁻¹ x`` and ``z``, the KKT conditions
checked here, and each stage applied to numpy columns against the same stage applied to every
row in Python floats (bit for bit).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shields.lanes import columns
from shields.norms import CompositeNorm
from shields.simplex import Simplex

PROPS = settings(max_examples=30, deadline=None)


@st.composite
def problems(draw: st.DrawFn, n: int | None = None) -> tuple[list[np.ndarray], np.ndarray]:
    """3-4 SPD matrices (condition below about 100) in R^2 or R^3, and 60 states."""
    n = draw(st.integers(2, 3)) if n is None else n
    N = draw(st.integers(3, 4))
    A = draw(arrays(np.float64, (N, n, n), elements=st.floats(-1.0, 1.0)))
    c = draw(arrays(np.float64, (N,), elements=st.floats(0.05, 1.0)))
    X = draw(arrays(np.float64, (60, n), elements=st.floats(-10.0, 10.0)))
    return [A[j] @ A[j].T + c[j] * np.eye(n) for j in range(N)], X


def f_of(Q: list[np.ndarray], gam: np.ndarray, x: np.ndarray) -> float:
    return float(x @ np.linalg.solve(sum(g * Qj for g, Qj in zip(gam, Q, strict=True)), x))


def rows_of(out: tuple, i: int) -> list:
    return [v if isinstance(v, bool | int) else v[i].item() for v in out]


@PROPS
@given(case=problems())
def test_every_stage_on_columns_equals_it_on_each_row(case: tuple) -> None:
    Q, X = case
    S = Simplex(Q)
    x = columns(X)
    N = S.N
    # as in CompositeNorm: lanes of rows a stage does not select may overflow harmlessly
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        vertex = S.vertex(x)
        j0, k = vertex[N + 2], vertex[N + 3]
        edge = S.edge(x, j0, k)
        gam = edge[1 : N + 1]
        triangle = S.triangle(x, *gam) if S.triangles else None
        faces = S.faces(x, *gam)
    stages = [
        ("vertex", vertex, lambda r, i: S.vertex(r)),
        ("edge", edge, lambda r, i: S.edge(r, int(j0[i]), int(k[i]))),
        ("faces", faces, lambda r, i: S.faces(r, *_at(gam, i))),
    ]
    if triangle is not None:
        stages.append(("triangle", triangle, lambda r, i: S.triangle(r, *_at(gam, i))))
    for name, cols, one in stages:
        for i, r in enumerate(X.tolist()):
            assert one(r, i) == tuple(rows_of(cols, i)), (name, i)


def _at(gam: tuple, i: int) -> list[float]:
    return [float(g[i]) for g in gam]


@PROPS
@given(case=problems())
def test_each_stage_returns_the_value_at_its_weights(case: tuple) -> None:
    """Every stage's value is ``f(γ)`` at its own feasible ``γ``; rows it does not leave open
    pass the KKT test ``max_j zᵀ Q_j z ≤ f (1 + 1e-12)``."""
    Q, X = case
    S, N = Simplex(Q), len(Q)
    x = columns(X)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        vertex = S.vertex(x)
        edge = S.edge(x, vertex[N + 2], vertex[N + 3])
        outs = [(vertex[: N + 2]), edge]
        if S.triangles:
            outs.append(S.triangle(x, *edge[1 : N + 1]))
        outs.append((*S.faces(x, *edge[1 : N + 1]), np.zeros(len(X), bool)))
    for out in outs:
        f, gam, still_open = out[0], np.stack(out[1 : N + 1], axis=1), out[N + 1]
        assert np.all(gam >= 0.0)
        np.testing.assert_allclose(gam.sum(axis=1), 1.0, rtol=1e-14)
        for xi, fi, gi, oi in zip(X, f, gam, np.broadcast_to(still_open, f.shape), strict=True):
            ref = f_of(Q, gi, xi)
            assert abs(fi - ref) <= 1e-11 * ref + 1e-300
            if not oi:
                z = np.linalg.solve(sum(g * Qj for g, Qj in zip(gi, Q, strict=True)), xi)
                assert max(z @ Qj @ z for Qj in Q) <= ref * (1 + 1e-12) + 1e-300


@settings(max_examples=15, deadline=None)
@given(case=problems(n=3))
def test_triangle_stage_agrees_with_the_newton_faces(case: tuple) -> None:
    """Two routes to a face of three ellipsoids in R^3: the dual point and Newton steps."""
    Q, X = case
    auto, general = CompositeNorm(Q), CompositeNorm(Q, method="general")
    np.testing.assert_allclose(auto.squared(X), general.squared(X), rtol=1e-12, atol=1e-300)
