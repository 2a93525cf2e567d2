"""The slab of the vertices' hull (shields/slab.py) against a linear-programming oracle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from shields.slab import edge_ends, slab_points, vertex_pairs


def _case(seed: int, nv: int, n: int, width: float):
    rng = np.random.default_rng(seed)
    xhat = rng.normal(size=(1, nv, n))
    c0 = np.zeros(n)
    c0[0] = 1.0
    s = xhat @ c0
    y = rng.uniform(s.min() - 0.2, s.max() + 0.2)
    return xhat, s, np.array([y - width]), np.array([y + width]), c0


def _lp_over_the_slice(X: np.ndarray, c0: np.ndarray, lo: float, hi: float, cost: np.ndarray):
    """min cost·λ over the convex coordinates λ of the hull's points z = Xᵀλ in the slab."""
    return linprog(
        cost,
        A_ub=np.vstack([X @ c0, -(X @ c0)]),
        b_ub=[hi, -lo],
        A_eq=np.ones((1, len(X))),
        b_eq=[1.0],
        bounds=[(0, None)] * len(X),
        method="highs",
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    nv=st.integers(2, 6),
    n=st.integers(1, 3),
    width=st.sampled_from([0.0, 1e-3, 0.05, 0.5]),
)
def test_the_valid_ends_span_the_slice_of_the_hull(seed: int, nv: int, n: int, width: float):
    """For any direction g, max g·z over conv{x̂_i} ∩ slab (an LP over the convex
    coordinates) equals the max over the valid points: they include the slice's vertices,
    and lie in the slice."""
    xhat, s, lo, hi, c0 = _case(seed, nv, n, width)
    points, valid = slab_points(xhat, s, lo, hi, vertex_pairs(nv))
    X = xhat[0]
    feasible = _lp_over_the_slice(X, c0, lo[0], hi[0], np.zeros(nv))
    mine = points[0][valid[0]]
    assert (len(mine) > 0) == (feasible.status == 0)
    if not len(mine):
        return
    assert np.all(mine @ c0 >= lo[0] - 1e-9) and np.all(mine @ c0 <= hi[0] + 1e-9)
    rng = np.random.default_rng(seed + 1)
    for g in rng.normal(size=(5, n)):
        best = _lp_over_the_slice(X, c0, lo[0], hi[0], -(X @ g))
        assert float(np.max(mine @ g)) == pytest.approx(-best.fun, abs=1e-7)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), nv=st.integers(2, 6), width=st.floats(0.0, 0.5))
def test_one_env_on_floats_gives_the_batched_points(seed: int, nv: int, width: float) -> None:
    xhat, s, lo, hi, _ = _case(seed, nv, 2, width)
    i, j = vertex_pairs(nv)
    points, valid = slab_points(xhat, s, lo, hi, (i, j))
    edges = list(zip(i.tolist(), j.tolist(), strict=True))
    starts, stops, first, second = edge_ends(s[0].tolist(), float(lo[0]), float(hi[0]), edges)
    X = xhat[0]
    ends = zip(first * 2, second * 2, starts + stops, strict=True)
    mine = [X[a] + t * (X[b] - X[a]) for a, b, t in ends]
    expected = points[0][valid[0]]
    assert len(mine) == len(expected)
    if mine:
        np.testing.assert_array_equal(np.array(mine), expected)


def test_an_edge_of_constant_output_inside_the_slab_is_kept_whole() -> None:
    xhat = np.array([[[0.5, 1.0], [0.5, -2.0]]])
    s = xhat[..., 0]
    points, valid = slab_points(xhat, s, np.array([0.5]), np.array([0.5]), vertex_pairs(2))
    assert valid.all()
    np.testing.assert_array_equal(points[0], xhat[0])
