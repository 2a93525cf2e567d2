"""Tests of shields.edge: the exact minimiser of the composite norm (20) on one simplex edge.

References: bounded scalar minimisation (``scipy.optimize.minimize_scalar``) of the edge
function ``f(γ) = Σ w_i² / (λ_i + γ (1 - λ_i))``, its derivative's sign, and the closed form
against the Newton iteration (two independent routes for n = 2).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import minimize_scalar

from shields.edge import closed_form_applies, edge_parameters, edge_value, edge_weight
from shields.lanes import columns

PROPS = settings(max_examples=60, deadline=None)


def f_edge(w: np.ndarray, lam: np.ndarray, g: float) -> float:
    return float(np.sum(w**2 / (lam + g * (1.0 - lam))))


def df_edge(w: np.ndarray, lam: np.ndarray, g: float) -> float:
    return float(-np.sum(w**2 * (1.0 - lam) / (lam + g * (1.0 - lam)) ** 2))


def best_on_edge(w: np.ndarray, lam: np.ndarray) -> float:
    res = minimize_scalar(
        lambda g: f_edge(w, lam, g), bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-12}
    )
    return min(res.fun, f_edge(w, lam, 0.0), f_edge(w, lam, 1.0))


def eigenvalues(n: int) -> st.SearchStrategy:
    """Ascending generalised eigenvalues in [1e-2, 1e2], as a log-uniform draw."""
    return arrays(np.float64, (n,), elements=st.floats(-2.0, 2.0)).map(lambda e: np.sort(10.0**e))


def states(n: int) -> st.SearchStrategy:
    return arrays(np.float64, (n,), elements=st.floats(-10.0, 10.0)).map(
        lambda w: np.where(np.abs(w) < 1e-100, 0.0, w)
    )


@PROPS
@given(data=st.data(), n=st.integers(2, 5))
def test_newton_finds_the_edge_minimum(data: st.DataObject, n: int) -> None:
    lam, w = data.draw(eigenvalues(n)), data.draw(states(n))
    par = edge_parameters(lam, closed=False).tolist()
    g = edge_weight(w.tolist(), par, closed=False)
    assert 0.0 <= g <= 1.0
    f, v = edge_value(w.tolist(), par, g)
    assert f == np.float64(f) and abs(f - f_edge(w, lam, g)) <= 1e-14 * f + 1e-300
    np.testing.assert_allclose(v, w / (lam + g * (1.0 - lam)), rtol=1e-15)
    # optimal: no bounded search beats it, and f' vanishes inside or points outwards at an end
    assert f <= best_on_edge(w, lam) * (1.0 + 1e-13) + 1e-300
    scale = float(np.sum(w**2 * np.abs(1.0 - lam) / np.minimum(lam, 1.0) ** 2)) + 1e-300
    d = df_edge(w, lam, g)
    if 0.0 < g < 1.0:
        assert abs(d) <= 1e-10 * scale
    elif g == 0.0:
        assert d >= -1e-10 * scale
    else:
        assert d <= 1e-10 * scale


@PROPS
@given(data=st.data())
def test_spelled_out_newton_equals_the_loop(data: st.DataObject) -> None:
    """n = 3 runs Newton's sums spelled out; an inert fourth coordinate (w = 0, λ = 1, which
    adds exact zeros) sends the same edge through the plain loop, bit for bit."""
    lam, w = data.draw(eigenvalues(3)), data.draw(states(3)).tolist()
    three = edge_parameters(lam, closed=False).tolist()
    four = edge_parameters(np.append(lam, 1.0), closed=False).tolist()
    assert edge_weight(w, three, closed=False) == edge_weight([*w, 0.0], four, closed=False)


@PROPS
@given(data=st.data())
def test_closed_form_equals_newton_in_the_plane(data: st.DataObject) -> None:
    l1 = data.draw(st.floats(1e-2, 1.0, exclude_max=True))
    l2 = data.draw(st.floats(1.0, 1e2, exclude_min=True))
    lam, w = np.array([l1, l2]), data.draw(states(2))
    assert closed_form_applies(lam)
    closed, newton = edge_parameters(lam, True).tolist(), edge_parameters(lam, False).tolist()
    g_closed = edge_weight(w.tolist(), closed, closed=True)
    g_newton = edge_weight(w.tolist(), newton, closed=False)
    f_closed = edge_value(w.tolist(), closed, g_closed)[0]
    f_newton = edge_value(w.tolist(), newton, g_newton)[0]
    assert abs(f_closed - f_newton) <= 1e-14 * f_newton + 1e-300
    assert f_closed <= best_on_edge(w, lam) * (1.0 + 1e-13) + 1e-300


@PROPS
@given(data=st.data(), n=st.integers(2, 4), closed=st.booleans())
def test_floats_and_columns_agree_bit_for_bit(data: st.DataObject, n: int, closed: bool) -> None:
    lam = data.draw(eigenvalues(n))
    closed = closed and closed_form_applies(lam)
    W = data.draw(arrays(np.float64, (7, n), elements=st.floats(-10.0, 10.0)))
    par = edge_parameters(lam, closed).tolist()
    g_cols = edge_weight(columns(W), par, closed)
    f_cols = edge_value(columns(W), par, g_cols)[0]
    for i, w in enumerate(W.tolist()):
        g = edge_weight(w, par, closed)
        assert g == g_cols[i] and edge_value(w, par, g)[0] == f_cols[i]


def test_endpoints_and_degenerate_states() -> None:
    lam = np.array([0.25, 1.0, 4.0])
    par = edge_parameters(lam, closed=False).tolist()
    # only the coordinate with λ < 1: d_1 grows with γ, so γ = 1 is optimal, and vice versa
    assert edge_weight([1.0, 0.0, 0.0], par, closed=False) == 1.0
    assert edge_weight([0.0, 0.0, 1.0], par, closed=False) == 0.0
    assert edge_weight([0.0, 1.0, 0.0], par, closed=False) in (0.0, 1.0)  # f is flat
    f, _ = edge_value([0.0, 0.0, 0.0], par, edge_weight([0.0, 0.0, 0.0], par, closed=False))
    assert f == 0.0
    closed = edge_parameters(np.array([0.5, 2.0]), closed=True).tolist()
    assert edge_weight([0.0, 0.0], closed, closed=True) == 0.0


def test_underflowing_states_still_give_a_weight() -> None:
    # Below |w| of about 1e-154 the sums of the secant start underflow to 0 on both sides; a
    # row of floats divided by zero there, and a column started from NaN.
    par = edge_parameters(np.array([0.25, 0.5, 4.0]), closed=False).tolist()
    w = [1e-156, 3e-157, 2e-156]
    g = edge_weight(w, par, closed=False)
    assert 0.0 <= g <= 1.0
    assert edge_weight(columns(np.array([w, w])), par, closed=False).tolist() == [g, g]
