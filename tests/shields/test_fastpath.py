"""The single-env float kernel does exactly what the batched numpy core does."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from safe_exo_env.exo import paper_problem
from shields import (
    Certificate,
    InvalidStateError,
    fastpath,
    load_problem,
    synthesize,
)
from shields.core import ShieldCore
from shields.fastpath import BatchOfOne, ScalarShield, offset_table
from shields.margin import GrowthBounds
from shields.norms import CompositeNorm, PairForm


def pair_constants(lam: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Constants of :func:`pair_norm_squared` for eigenvalues ``λ_1 < 1 < λ_2``."""
    l1, l2 = float(lam[0]), float(lam[1])
    return l1, l2, math.sqrt(1.0 - l1), math.sqrt(l2 - 1.0), 1.0 - l1, l2 - 1.0


def pair_norm_squared(w1: float, w2: float, c: tuple[float, ...]) -> float:
    """``‖x‖_c²`` of two ellipsoids in the plane from diagonal coordinates ``w = T x``.

    ``f'(γ) = 0`` reads ``s_1 / d_1 = s_2 / d_2`` with ``s_i = |w_i| sqrt|1 − λ_i|``: a linear
    equation in ``γ`` whose root, clipped to ``[0, 1]``, is the minimiser. The unscaled form
    of the closed form, kept here as an oracle derived independently of ``PairForm``.
    """
    l1, l2, r1, r2, e1, e2 = c
    s1 = abs(w1) * r1
    s2 = abs(w2) * r2
    num = s1 * l2 - s2 * l1
    if num <= 0.0:  # γ = 0
        return w1 * w1 / l1 + w2 * w2 / l2
    den = s1 * e2 + s2 * e1
    if num >= den:  # γ = 1
        return w1 * w1 + w2 * w2
    g = num / den
    return w1 * w1 / (l1 + g * e1) + w2 * w2 / (l2 - g * e2)


@pytest.fixture(scope="module")
def growth(paper_certificate: Certificate) -> GrowthBounds:
    return GrowthBounds.compute(paper_certificate)


def _drive(kernel, ys: np.ndarray, us: np.ndarray) -> list[tuple]:
    kernel.reset(float(ys[0]))
    out = []
    for k in range(len(us)):
        b_hat = kernel.observe(float(us[k]), float(ys[k + 1]))
        out.append((b_hat, kernel.backup, kernel.y, kernel.theta))
    return out


def _signals(seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ys = np.cumsum(rng.normal(0, 0.02, steps + 1)) * rng.uniform(0.1, 3.0)
    return ys, rng.uniform(-1.2, 1.2, steps)


def _assert_same(fast: list[tuple], ref: list[tuple]) -> None:
    for a, b in zip(fast, ref, strict=True):
        assert a[0] == pytest.approx(b[0], rel=1e-9, abs=1e-12)
        assert a[1:3] == b[1:3]
        np.testing.assert_allclose(a[3], b[3], rtol=1e-9, atol=1e-12)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(0, 2**31 - 1), dt=st.sampled_from([0.005, 0.02, 0.05]))
def test_scalar_kernel_matches_the_numpy_core(
    paper_certificate: Certificate, growth: GrowthBounds, seed, dt
) -> None:
    ys, us = _signals(seed, 400)
    fast = ScalarShield.from_core(ShieldCore(paper_certificate, dt, u_max=1.2, growth=growth))
    ref = BatchOfOne(ShieldCore(paper_certificate, dt, u_max=1.2, growth=growth))
    assert fast is not None
    _assert_same(_drive(fast, ys, us), _drive(ref, ys, us))


def test_kernel_in_filter_coordinates_matches_too(
    paper_certificate: Certificate, growth: GrowthBounds, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With no modal basis allowed, the kernel runs on the filter states themselves."""
    monkeypatch.setattr(fastpath, "_MODAL_COND", 0.0)
    core = ShieldCore(paper_certificate, 0.02, u_max=1.2, growth=growth)
    fast = ScalarShield.from_core(core)
    assert fast is not None and np.array_equal(fast.basis, np.eye(4))
    ys, us = _signals(3, 600)
    _assert_same(_drive(fast, ys, us), _drive(BatchOfOne(core), ys, us))


@pytest.mark.parametrize("source", ["paper", "third_order"])
def test_one_ellipsoid_kernel_matches_the_numpy_core(source: str) -> None:
    """One direction, so one ellipsoid: ``‖x‖_c = |T x|`` in any dimension (here n = 2, 3)."""
    if source == "paper":
        problem = paper_problem()
    else:
        problem = load_problem(Path(__file__).parents[2] / "examples" / "third_order.toml")
    cert = synthesize(dataclasses.replace(problem, directions=problem.directions[-1:]))
    core = ShieldCore(cert, 0.02, u_max=cert.u_max)
    fast = ScalarShield.from_core(core)
    assert fast is not None and cert.composite.diagonal_form()[1] is None
    ys, us = _signals(5, 300)
    ys, us = 0.2 * ys, us * cert.u_max / 1.2
    _assert_same(_drive(fast, ys, us), _drive(BatchOfOne(core), ys, us))


def test_two_ellipsoids_in_three_dimensions_match_the_numpy_core(
    third_order_certificate: Certificate,
) -> None:
    """n = 3, two ellipsoids, 16 vertices: the kernel's unrolled Newton iteration."""
    cert = third_order_certificate
    core = ShieldCore(cert, 0.02, u_max=cert.u_max)
    fast = ScalarShield.from_core(core)
    assert fast is not None and "def pair_min(w0, w1, w2):" in fast.source
    ys, us = _signals(7, 400)
    ys, us = 0.3 * ys, us * cert.u_max / 1.2
    _assert_same(_drive(fast, ys, us), _drive(BatchOfOne(core), ys, us))


def test_three_ellipsoids_have_no_kernel() -> None:
    problem = paper_problem()
    directions = np.array([[1.0, 0.0], [1.0, 12.0], [1.0, 5.0]])
    cert = synthesize(dataclasses.replace(problem, directions=directions))
    assert cert.composite.n_ellipsoids == 3
    assert ScalarShield.from_core(ShieldCore(cert, 0.02, u_max=1.2)) is None


def _spd(draw: st.DrawFn, n: int) -> np.ndarray:
    A = np.array(draw(st.lists(st.floats(-2.0, 2.0), min_size=n * n, max_size=n * n)))
    return A.reshape(n, n) @ A.reshape(n, n).T + 0.05 * np.eye(n)


@st.composite
def _pairs(draw: st.DrawFn) -> tuple[list[np.ndarray], np.ndarray]:
    n = draw(st.integers(3, 4))
    Q = [_spd(draw, n), _spd(draw, n)]
    x = np.array(draw(st.lists(st.floats(-10.0, 10.0), min_size=n, max_size=n)))
    return Q, x


@settings(max_examples=200, deadline=None)
@given(case=_pairs())
def test_generated_newton_equals_the_norm(case) -> None:
    """The unrolled Newton of two ellipsoids against the general (active-set) method."""
    Q, x = case
    norm = CompositeNorm(Q)
    diag = norm.diagonal_form()
    assume(diag is not None and diag[1] is not None)  # else one ellipsoid contains the other
    T, lam = diag
    scope: dict = {}
    exec(fastpath.newton_source(lam), scope)
    f = scope["pair_min"](*(T @ x).tolist())
    oracle = float(CompositeNorm(Q, method="general")(x))
    assert math.sqrt(f) == pytest.approx(oracle, rel=1e-9, abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(
    l1=st.floats(1e-3, 0.999),
    l2=st.floats(1.001, 1e3),
    w=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
)
def test_generated_pair_norm_equals_the_closed_form_and_the_norm(l1, l2, w) -> None:
    """The rescaled closed form of the module docstring, against pair_norm_squared and against
    the composite norm of the two ellipsoids ``diag(1, 1)`` and ``diag(λ_1, λ_2)``."""
    form = PairForm.of((l1, l2))
    lines = fastpath._pair_lines("p1", "p2", form)
    p = form.D @ np.array(w)
    local = {"p1": float(p[0]), "p2": float(p[1])}
    exec("\n".join(lines), {}, local)
    expected = pair_norm_squared(w[0], w[1], pair_constants(np.array([l1, l2])))
    assert local["f"] == pytest.approx(expected, rel=1e-11, abs=1e-300)
    oracle = CompositeNorm([np.eye(2), np.diag([l1, l2])], method="general")
    assert math.sqrt(local["f"]) == pytest.approx(float(oracle(np.array(w))), rel=1e-9, abs=1e-12)
    batched = form.squared(p[None, :])[0]  # the numpy form, as CompositeNorm uses it
    assert batched == pytest.approx(local["f"], rel=1e-14, abs=1e-300)


def test_modal_basis_only_for_real_eigenvalues() -> None:
    real = np.array([[0.9, 0.1], [0.0, 0.5]])
    Phi = np.block([[real, np.zeros((2, 2))], [np.zeros((2, 2)), real]])
    V = fastpath._modal_basis(Phi)
    D = np.linalg.solve(V, Phi @ V)
    np.testing.assert_allclose(D, np.diag(np.diag(D)), atol=1e-15)
    rotation = np.array([[0.9, -0.2], [0.2, 0.9]])  # complex pair
    Phi_c = np.block([[rotation, np.zeros((2, 2))], [np.zeros((2, 2)), rotation]])
    assert np.array_equal(fastpath._modal_basis(Phi_c), np.eye(4))
    coupled = Phi.copy()
    coupled[0, 3] = 0.1
    assert np.array_equal(fastpath._modal_basis(coupled), np.eye(4))


@pytest.mark.parametrize("eps0", [0.0, 0.5, 1.0, 3.0])
@pytest.mark.parametrize("dt", [0.005, 0.05])
def test_offset_table_is_the_time_varying_part_and_its_tail_bounds_the_rest(
    paper_certificate: Certificate, growth: GrowthBounds, eps0: float, dt: float
) -> None:
    core = ShieldCore(paper_certificate, dt, u_max=1.2, eps0_bound=eps0, growth=growth)
    model = core.model
    table, tail = offset_table(model)
    foh = model.foh_table
    k = np.arange(len(table) + 5000)
    exact = eps0 * model.decay**k + foh[np.minimum(k, len(foh) - 1)] - 1.0
    np.testing.assert_allclose(table, exact[: len(table)], rtol=0, atol=1e-15)
    assert np.all(exact[len(table) :] <= tail)
    assert tail - exact[-1] <= 2e-16 + eps0 * model.decay ** len(table)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_measurement_raises_and_leaves_the_state(
    paper_certificate: Certificate, growth: GrowthBounds, bad: float
) -> None:
    for kernel in (
        ScalarShield.from_core(ShieldCore(paper_certificate, 0.02, u_max=1.2, growth=growth)),
        BatchOfOne(ShieldCore(paper_certificate, 0.02, u_max=1.2, growth=growth)),
    ):
        kernel.reset(0.1)
        kernel.observe(0.3, 0.12)
        before = (kernel.b_hat, kernel.backup)
        with pytest.raises(InvalidStateError, match="not finite"):
            kernel.observe(0.3, bad)
        assert (kernel.b_hat, kernel.backup) == before
        with pytest.raises(InvalidStateError, match="not finite"):
            kernel.reset(bad)


def test_kernel_survives_pickle_and_deepcopy(
    paper_certificate: Certificate, growth: GrowthBounds
) -> None:
    kernel = ScalarShield.from_core(ShieldCore(paper_certificate, 0.02, u_max=1.2, growth=growth))
    ys, us = _signals(9, 200)
    _drive(kernel, ys[:101], us[:100])
    clones = [pickle.loads(pickle.dumps(kernel)), copy.deepcopy(kernel)]
    for k in range(100, 200):
        b = kernel.observe(float(us[k]), float(ys[k + 1]))
        assert all(c.observe(float(us[k]), float(ys[k + 1])) == b for c in clones)
