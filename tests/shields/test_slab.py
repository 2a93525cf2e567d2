"""The slab of the vertices' hull (shields/slab.py) against a linear-programming oracle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from shields.errors import InvalidStateError
from shields.norms import CompositeNorm
from shields.slab import (
    SlabModel,
    along,
    largest_on_slab,
    meets_hull,
    slab_cut,
    slab_max,
    vertex_pairs,
)


def _case(seed: int, nv: int, n: int, width: float, batch: int = 1):
    rng = np.random.default_rng(seed)
    xhat = rng.normal(size=(batch, nv, n))
    c0 = np.zeros(n)
    c0[0] = 1.0
    s = xhat @ c0
    y = rng.uniform(s.min(axis=1) - 0.2, s.max(axis=1) + 0.2)
    return xhat, s, y - width, y + width, c0


def _valid_points(xhat: np.ndarray, s: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Both ends of every edge's part inside the slab, from the rule over a batch of one."""
    points = []
    for i, j in zip(*vertex_pairs(xhat.shape[1]), strict=True):
        valid, t_a, t_b = slab_cut(s[:, i], s[:, j], lo, hi)
        if valid[0]:
            points += [along(xhat[0, i], xhat[0, j], t[0]) for t in (t_a, t_b)]
    return np.array(points)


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
    mine = _valid_points(xhat, s, lo, hi)
    X = xhat[0]
    feasible = _lp_over_the_slice(X, c0, lo[0], hi[0], np.zeros(nv))
    assert (len(mine) > 0) == (feasible.status == 0)
    if not len(mine):
        return
    assert np.all(mine @ c0 >= lo[0] - 1e-9) and np.all(mine @ c0 <= hi[0] + 1e-9)
    rng = np.random.default_rng(seed + 1)
    for g in rng.normal(size=(5, n)):
        best = _lp_over_the_slice(X, c0, lo[0], hi[0], -(X @ g))
        assert float(np.max(mine @ g)) == pytest.approx(-best.fun, abs=1e-7)


def _model(nv: int, c0: np.ndarray) -> SlabModel:
    return SlabModel.for_vertices(nv, c0, 1.0, 0.0)


def _norm(seed: int, n: int, k: int) -> CompositeNorm:
    rng = np.random.default_rng(seed)
    mats = []
    for _ in range(k):
        A = rng.normal(size=(n, n))
        mats.append(A @ A.T + 0.3 * np.eye(n))
    return CompositeNorm(mats)


def _lanes(xhat: np.ndarray, slab: SlabModel) -> np.ndarray:
    ends = xhat if slab.ends is None else xhat[:, slab.ends]
    return np.ascontiguousarray(ends.transpose(2, 1, 0))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    nv=st.integers(2, 5),
    n=st.integers(2, 3),
    k=st.integers(1, 3),
    width=st.sampled_from([0.0, 1e-3, 0.05, 0.5]),
)
def test_the_batch_takes_the_largest_norm_of_the_valid_ends(
    seed: int, nv: int, n: int, k: int, width: float
) -> None:
    """slab_max is the largest composite norm over the valid ends of each env (−inf when the
    slab misses the hull), and the float path gives the same number for each env: −inf
    exactly when the slab misses the hull (where meets_hull is False), None exactly when it
    holds all of it."""
    xhat, s, lo, hi, c0 = _case(seed, nv, n, width, batch=7)
    slab, norm = _model(nv, c0), _norm(seed, n, k)
    y = 0.5 * (lo + hi)
    got = slab_max(_lanes(xhat, slab), y, np.full(7, width), slab, norm)
    for env in range(7):
        points = _valid_points(
            xhat[env : env + 1], s[env : env + 1], lo[env : env + 1], hi[env : env + 1]
        )
        want = float(np.max(norm(points))) if len(points) else -np.inf
        assert got[env] == pytest.approx(want, rel=1e-12, abs=1e-15)
        single = largest_on_slab(xhat[env], float(y[env]), width, slab, norm)
        holds_all = lo[env] <= s[env].min() and s[env].max() <= hi[env]
        met = meets_hull(s[env].min(), s[env].max(), float(y[env]), 0.5 * (hi[env] - lo[env]))
        if holds_all:
            assert single is None
        elif not len(points):
            assert single == -np.inf and not met
        else:
            assert met
            assert single == got[env]


_REALS = st.floats(-1e6, 1e6, allow_nan=False) | st.sampled_from([0.0, 1e-300, -1e-300, 1.0])


@settings(max_examples=300, deadline=None)
@given(si=_REALS, sj=_REALS, lo=_REALS, width=st.floats(0.0, 1e6))
def test_the_fractions_stay_on_the_edge_unclipped(si: float, sj: float, lo: float, width: float):
    """Without clipping, rounding keeps every fraction in [0, 1], for edges that meet the slab
    and edges that miss it, nearly flat ones included; floats and arrays agree."""
    hi = lo + width
    valid, t_a, t_b = slab_cut(si, sj, lo, hi)
    assert valid == (max(lo, min(si, sj)) <= min(hi, max(si, sj)))
    assert 0.0 <= t_a <= 1.0 and 0.0 <= t_b <= 1.0
    arrays = slab_cut(*(np.array([v]) for v in (si, sj, lo, hi)))
    assert [bool(arrays[0][0]), float(arrays[1][0]), float(arrays[2][0])] == [valid, t_a, t_b]


def test_an_edge_of_constant_output_inside_the_slab_is_kept_whole() -> None:
    valid, t_a, t_b = slab_cut(0.5, 0.5, 0.5, 0.5)
    assert (valid, t_a, t_b) == (True, 0.0, 1.0)
    valid, t_a, t_b = slab_cut(np.array([0.5]), np.array([0.5]), np.array([0.5]), np.array([0.5]))
    assert valid.all() and t_a[0] == 0.0 and t_b[0] == 1.0
    assert slab_cut(0.5, 0.5, 0.6, 0.7)[0] is False


def test_a_non_finite_estimate_is_refused() -> None:
    xhat, _, lo, hi, c0 = _case(0, 2, 2, 0.1)
    xhat[0, 1, 1] = np.nan
    slab = _model(2, c0)
    with pytest.raises(InvalidStateError, match="finite"):
        slab_max(_lanes(xhat, slab), 0.5 * (lo + hi), np.full(1, 0.1), slab, _norm(0, 2, 2))
