"""The drift remainder against the true state of a finely simulated plant whose coefficients move.

The oracle integrates ``ẋ = A(p(t)) x + b(p(t)) u`` with classical Runge-Kutta on sub-steps of
``h / SUBSTEPS``, the coefficients linear within each sub-step and rate-limited; it never uses
the bound's own tables.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.linalg import expm

from shields import Certificate, InvalidStateError, ShieldConfigError, ShieldCore
from shields.drift import DriftBound, DriftModel, drift_channels
from shields.estimator import BatchEstimator, EstimatorModel, offset_tables
from shields.margin import GrowthBounds, sampled_data_margin
from shields.slab import slab_max

H = 0.02
SUBSTEPS = 20
FIXTURE_OK = [HealthCheck.function_scoped_fixture]


def rate_limited(rng: np.random.Generator, kind: str, nodes: int, dt: float, lo, hi, rate):
    """One coefficient path on ``nodes`` grid points ``dt`` apart, ``|ṗ| ≤ rate`` in ``[lo, hi]``.

    ``triangle``: the adversary's, at the full rate between the ends; ``random``: slopes drawn
    in ``[−rate, rate]`` and held for random stretches, clipped (which keeps the rate bound).
    """
    t = np.arange(nodes) * dt
    width = hi - lo
    if kind == "triangle":
        z = np.mod(rate * t + rng.uniform(0.0, 2.0 * width), 2.0 * width)
        return lo + width - np.abs(z - width)
    hold = rng.integers(1, 400, size=nodes)
    slopes = rng.uniform(-rate, rate, size=nodes)[np.cumsum(rng.random(nodes) < 1.0 / hold) % nodes]
    path = np.empty(nodes)
    path[0] = rng.uniform(lo, hi)
    for i in range(1, nodes):
        path[i] = min(max(path[i - 1] + slopes[i] * dt, lo), hi)
    return path


def _rhs(z: np.ndarray, a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``A(p) z + b(p) u`` in the observable canonical form (4)-(5), batched over rows."""
    shifted = np.concatenate([z[:, 1:], np.zeros((len(z), 1))], axis=1)
    return -a * z[:, :1] + shifted + b * u[:, None]


def simulate(a_path, b_path, u, x0=None, h=H, substeps=SUBSTEPS):
    """True states at every sub-step, ``(N, T·S + 1, n)`` (samples: ``[:, ::S]``).

    :param a_path: ``(N, T·S + 1, n)`` coefficients at the sub-step nodes, linear between.
    :param b_path: likewise.
    :param u: ``(N, T)`` forces, held over each period.
    :param x0: the start ``(N, n)`` (default rest).
    """
    d = h / substeps
    x = np.zeros(a_path[:, 0].shape) if x0 is None else x0
    fine = [x]
    for k in range(u.shape[1]):
        uk = u[:, k]
        for m in range(substeps):
            i = k * substeps + m
            a0, a1, b0, b1 = a_path[:, i], a_path[:, i + 1], b_path[:, i], b_path[:, i + 1]
            am, bm = (a0 + a1) / 2.0, (b0 + b1) / 2.0
            k1 = _rhs(x, a0, b0, uk)
            k2 = _rhs(x + 0.5 * d * k1, am, bm, uk)
            k3 = _rhs(x + 0.5 * d * k2, am, bm, uk)
            k4 = _rhs(x + d * k3, a1, b1, uk)
            x = x + d / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            fine.append(x)
    return np.stack(fine, axis=1)


def exo_paths(rng, kinds, steps, rate, h=H, substeps=SUBSTEPS, be=12.0):
    """``(a, b)`` paths of the exoskeleton for stiffness paths of the given kinds in [4, 12]."""
    nodes = steps * substeps + 1
    kh = np.stack([rate_limited(rng, k, nodes, h / substeps, 4.0, 12.0, rate) for k in kinds])
    a = np.stack([np.full_like(kh, be), kh], axis=-1)
    b = np.stack([np.zeros_like(kh), kh], axis=-1)
    return a, b, kh


def bang_bang(rng, n_envs, steps, u_max, kh=None, substeps=SUBSTEPS):
    """Random switching at ``±ū``; with ``kh``, every other env pushes with the stiffness's
    direction (the adversary's choice: ``u − y`` largest while ``kh`` moves)."""
    flips = rng.random((n_envs, steps)) < rng.uniform(0.02, 0.2, size=(n_envs, 1))
    u = u_max * np.where(np.cumsum(flips, axis=1) % 2 == 0, 1.0, -1.0)
    if kh is not None:
        rising = np.sign(np.diff(kh[:, ::substeps], axis=1))
        u[1::2] = u_max * np.where(rising[1::2] >= 0.0, 1.0, -1.0)
    return u


def radius_of(cert: Certificate, fine: np.ndarray) -> float:
    """The level ``radius·Ω_c`` the trajectories stay in: ``min_j ‖x‖_{Q_j} ≥ ‖x‖_c`` on the
    sub-steps, and 5% for the peaks between them (as in ``test_estimator.py``)."""
    X = fine.reshape(-1, fine.shape[-1])
    quad_norms = [np.sqrt(np.einsum("ti,ij,tj->t", X, np.linalg.inv(Q), X)) for Q in cert.Q]
    return max(1.0, 1.05 * float(np.min(quad_norms, axis=0).max()))


def run_open_loop(cert, a, b, u, rate, *, horizon=None, substeps=SUBSTEPS, fine=None, h=H):
    """``B`` of the true state, ``B̂`` (35) and ``R`` at every sample, for open-loop inputs
    (``fine``: the simulated states, if the caller has them)."""
    fine = simulate(a, b, u, h=h, substeps=substeps) if fine is None else fine
    xs = fine[:, ::substeps]
    radius = radius_of(cert, fine)
    n_envs, steps = u.shape
    est = BatchEstimator(
        EstimatorModel.build(cert, h, eps0_bound=0.0, radius=radius, output_slab=False), n_envs
    )
    est.reset(eps0=0.0)
    drift = DriftBound.build(cert, h, rate, num_envs=n_envs, radius=radius, horizon=horizon)
    drift.reset()
    y = xs[..., 0]
    b_hat, rem = [est.barrier_bound()], [np.zeros(n_envs)]
    for k in range(steps):
        est.update(y[:, k], y[:, k + 1], u[:, k])
        b_hat.append(est.barrier_bound())
        rem.append(drift.update(u[:, k], y[:, k], y[:, k + 1]).copy())
    B = cert.norm(xs) - 1.0
    return B, np.stack(b_hat, axis=1), np.stack(rem, axis=1)


@pytest.mark.parametrize("rate", [0.2, 1.0, 4.0])
def test_bound_holds_against_the_true_state(paper_certificate: Certificate, rate: float) -> None:
    """``B ≤ B̂ + R`` at every sample, for adversarial and random stiffness paths at the full
    rate and bang-bang inputs; (35) alone breaks at the fast rate, so the test has teeth."""
    cert, rng = paper_certificate, np.random.default_rng(round(rate * 10))
    kinds, steps = ["triangle", "random"] * 3, 600
    a, b, kh = exo_paths(rng, kinds, steps, rate)
    u = bang_bang(rng, len(kinds), steps, cert.u_max, kh)
    fine = simulate(a, b, u)
    B, b_hat, rem = run_open_loop(cert, a, b, u, rate, fine=fine)
    assert np.all(B <= b_hat + rem + 1e-9), float(np.max(B - b_hat - rem))
    assert np.all(rem >= 0.0)
    # Between samples (shields.margin holds for any path in the polytope): a period that
    # starts with B̂ + R ≤ −m stays inside Ω_c at every sub-step.
    m = GrowthBounds.compute(cert).rise_margin(H)
    peaks = cert.norm(fine[:, 1:]).reshape(len(kinds), steps, SUBSTEPS).max(axis=2)
    cleared = b_hat[:, :-1] + rem[:, :-1] <= -m
    assert cleared.mean() > 0.3 and np.all(peaks[cleared] <= 1.0 + 1e-9)
    if rate == 4.0:
        assert np.any(B > b_hat), "the drift should break (35) alone here"


def test_a_short_table_stays_sound_through_its_tail(paper_certificate: Certificate) -> None:
    """Periods beyond the table enter through the tail bound ``T_c · max S_c``."""
    cert, rng = paper_certificate, np.random.default_rng(7)
    a, b, kh = exo_paths(rng, ["triangle", "random"], 400, 4.0)
    u = bang_bang(rng, 2, 400, cert.u_max, kh)
    B, b_hat, rem = run_open_loop(cert, a, b, u, 4.0, horizon=10)
    assert np.all(B <= b_hat + rem + 1e-9), float(np.max(B - b_hat - rem))


@pytest.mark.parametrize("rate", [1.0, 4.0])
def test_shield_switching_on_the_sum_keeps_the_state_inside(
    paper_certificate: Certificate, rate: float
) -> None:
    """The integration the core is to make: the switch of Fig. 3 on ``B̂ + R`` with the
    sampled-data thresholds of :mod:`shields.margin`. Bang-bang proposals, a stiffness drifting
    at the full rate: the true state stays in ``Ω_c`` at every sub-step, not only at samples."""
    cert, rng = paper_certificate, np.random.default_rng(11)
    n_envs, steps = 4, 500
    a, b, kh = exo_paths(rng, ["triangle", "random"] * 2, steps, rate)
    proposals = bang_bang(rng, n_envs, steps, cert.u_max, kh)
    square = np.sign(np.sin(2.0 * np.pi * np.arange(steps) * H / 8.0 + 0.1))
    proposals[::2] = cert.u_max * square  # long pushes that would leave Ω_c
    model = EstimatorModel.build(cert, H, eps0_bound=0.0, output_slab=False)
    margin = sampled_data_margin(model, b_upper=-0.01, b_lower=-0.02)
    core = ShieldCore(model, margin, u_max=cert.u_max, num_envs=n_envs)
    drift = DriftBound.build(cert, H, rate, num_envs=n_envs)
    core.reset(np.zeros(n_envs))
    drift.reset()
    m, x = core.margin, np.zeros((n_envs, 2))
    backup = core.b_hat >= m.b_upper
    worst, slack, backups = -np.inf, np.inf, 0
    for k in range(steps):
        core.backup = backup
        dec = core.decide(proposals[:, k])
        s = slice(k * SUBSTEPS, (k + 1) * SUBSTEPS + 1)
        fine = simulate(a[:, s], b[:, s], dec.u[:, None], x)
        y_prev = x[:, 0]
        x = fine[:, -1]
        worst = max(worst, float(cert.norm(fine).max()))
        b_hat = core.observe(dec.u, x[:, 0])
        bound = b_hat + drift.update(dec.u, y_prev, x[:, 0])
        slack = min(slack, float(np.min(bound - (cert.norm(x) - 1.0))))
        backup = np.where(backup, bound > m.b_lower, bound >= m.b_upper)
        backups += int(backup.sum())
    print(f"rate {rate}: max ‖x‖_c {worst:.4f}, min slack {slack:.4f}, backup {backups}")
    assert worst <= 1.0 + 1e-9, worst
    assert slack >= -1e-9, slack
    assert 0 < backups < n_envs * steps  # the shield acted, and handed control back


def test_the_exoskeleton_kernel_is_the_issues_integral(paper_certificate: Certificate) -> None:
    """One channel ``e_2 · Δkh (u − y)``; its table bounds ``∫ ‖e^{A0 s} e_2‖_c min(ρ s, Δkh) ds``
    over each period from above (scipy's quadrature on ``expm``), and tightly."""
    cert, rate = paper_certificate, 1.0
    model = DriftModel.build(cert, H, rate)
    (ch,) = model.channels
    assert ch.v == (0.0, 1.0) and ch.beta == ch.gamma == 8.0  # Δkh = 12 − 4
    e2 = np.array([0.0, 1.0])

    def kernel(s: float) -> float:
        return float(cert.norm(expm(cert.A0 * s) @ e2)) * min(rate * s, 8.0)

    for p in (0, 1, 5, 50, 200, 400, 587):  # the knee ρ s = Δkh is at p = 400
        exact = quad(kernel, p * H, (p + 1) * H, epsabs=1e-14, epsrel=1e-12)[0]
        table = ch.beta * model.weights[0, p]
        assert exact <= table <= exact * 1.05 + 1e-15, (p, exact, table)
    tail = quad(kernel, model.horizon * H, 200.0, limit=400)[0]
    assert tail <= ch.beta * model.tail[0]


_SIGNALS = st.lists(
    st.tuples(st.floats(-1.2, 1.2), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.booleans()),
    min_size=1,
    max_size=60,
)


@settings(max_examples=20, deadline=None, suppress_health_check=FIXTURE_OK)
@given(rows=st.lists(_SIGNALS, min_size=3, max_size=3), rate=st.floats(0.0, 8.0))
def test_a_batch_is_its_envs_apart(paper_certificate: Certificate, rows, rate: float) -> None:
    """Envs of one batch, reset at different steps, get what each gets alone; a bound at a
    higher rate is never lower; and at rate 0 nothing moves, so ``R = 0``."""
    cert, steps = paper_certificate, max(len(r) for r in rows)
    data = np.zeros((3, steps, 4))
    for i, r in enumerate(rows):
        data[i, : len(r)] = np.array(r, dtype=float)
    batch = DriftBound.build(cert, H, rate, num_envs=3, horizon=20)
    alone = [DriftBound.build(cert, H, rate, horizon=20) for _ in range(3)]
    faster = DriftBound.build(cert, H, rate + 1.0, num_envs=3, horizon=20)
    still = DriftBound.build(cert, H, 0.0, num_envs=3, horizon=20)
    for k in range(steps):
        u, y0, y1, restart = data[:, k, 0], data[:, k, 1], data[:, k, 2], data[:, k, 3] > 0
        batch.reset(restart)
        faster.reset(restart)
        for i in np.flatnonzero(restart):
            alone[i].reset()
        r = batch.update(u, y0, y1)
        mine = [
            a.update(u[i : i + 1], y0[i : i + 1], y1[i : i + 1])[0] for i, a in enumerate(alone)
        ]
        np.testing.assert_allclose(r, mine, rtol=1e-12, atol=0.0)
        assert np.all(faster.update(u, y0, y1) >= r)
        assert np.all(still.update(u, y0, y1) == 0.0)
    assert np.all(batch.remainder <= batch.model.limit * (1.0 + 1e-12))


def test_rate_zero_or_a_point_plant_has_no_channels(paper_certificate: Certificate) -> None:
    assert DriftModel.build(paper_certificate, H, 0.0).channels == ()
    point = SimpleNamespace(
        n=2, plant=SimpleNamespace(a=np.array([[12.0, 8.0]]), b=np.array([[0.0, 8.0]]))
    )
    assert drift_channels(point, 5.0) == []  # type: ignore[arg-type]


def _fake(a, b):
    a, b = np.array(a, float), np.array(b, float)
    return SimpleNamespace(n=a.shape[1], plant=SimpleNamespace(a=a, b=b))


def test_a_segment_whose_coefficients_move_apart_gets_two_channels() -> None:
    chans = drift_channels(
        _fake([[1.0, 2.0, 3.0], [1.0, 4.0, 3.0]], [[0.0, 0.0, 1.0], [0.0, 0.0, 3.0]]), 1.0
    )  # type: ignore[arg-type]
    assert sorted((c.beta, c.gamma) for c in chans) == [(0.0, 1.0), (1.0, 0.0)]
    assert all(c.rate == 0.5 and c.cap == 1.0 for c in chans)  # ‖d‖_∞ = 2


@pytest.mark.parametrize(
    ("a", "b", "rate", "word"),
    [
        ([[1.0, 2.0], [1.5, 2.0]], [[0.0, 1.0], [0.0, 1.0]], 1.0, "a1"),
        ([[1.0, 2.0], [1.0, 2.0]], [[0.5, 1.0], [1.0, 1.0]], 1.0, "b1"),
        ([[1.0, 2.0], [1.0, 3.0]], [[0.0, 1.0], [0.0, 1.0]], -1.0, "rate_bound"),
        ([[1.0, 2.0], [1.0, 3.0]], [[0.0, 1.0], [0.0, 1.0]], float("nan"), "rate_bound"),
        ([[1.0, 2.0], [1.0, 3.0]], [[0.0, 1.0], [0.0, 1.0]], [1.0, 1.0], "4 of them"),
    ],
)
def test_refusals_name_the_reason(a, b, rate, word) -> None:
    with pytest.raises(ShieldConfigError, match=word):
        drift_channels(_fake(a, b), rate)  # type: ignore[arg-type]


def test_bad_inputs_are_refused(paper_certificate: Certificate) -> None:
    cert = paper_certificate
    with pytest.raises(ShieldConfigError, match="dt"):
        DriftModel.build(cert, 0.0, 1.0)
    with pytest.raises(ShieldConfigError, match="horizon"):
        DriftModel.build(cert, H, 1.0, horizon=0)
    with pytest.raises(ShieldConfigError, match="radius"):
        DriftModel.build(cert, H, 1.0, radius=float("inf"))
    with pytest.raises(ShieldConfigError, match="num_envs"):
        DriftBound(DriftModel.build(cert, H, 1.0), 0)
    drift = DriftBound.build(cert, H, 1.0, num_envs=2)
    drift.update(np.array([0.5, 0.5]), np.array([0.1, 0.2]), np.array([0.2, 0.3]))
    before = drift.remainder.copy()
    with pytest.raises(InvalidStateError, match=r"env\(s\) \[1\]"):
        drift.update(np.array([0.5, np.nan]), np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(drift.remainder, before)


def test_general_polytope_needs_a1_fixed(third_order_certificate: Certificate) -> None:
    """A box with ``a1 ∈ [6, 7]``: a scalar rate lets ``a1`` move and is refused; rates per
    coefficient that hold ``a1`` give one channel per moving coefficient."""
    cert = third_order_certificate
    with pytest.raises(ShieldConfigError, match="a1"):
        DriftModel.build(cert, H, 1.0)
    model = DriftModel.build(cert, H, [0.0, 1.0, 1.0, 0.0, 0.0, 2.0])
    assert [(c.v, c.rate, c.beta, c.gamma) for c in model.channels] == [
        ((0.0, 1.0, 0.0), 1.0, 0.0, 1.0),
        ((0.0, 0.0, 1.0), 1.0, 0.0, 1.0),
        ((0.0, 0.0, 1.0), 2.0, 1.0, 0.0),
    ]


def test_general_polytope_bound_holds_against_the_true_state(
    third_order_certificate: Certificate,
) -> None:
    """The third-order box plant with ``a2``, ``a3`` and ``b3`` drifting at their rates
    (``a1`` fixed at a corner): ``B ≤ B̂ + R`` at every sample."""
    cert, rng = third_order_certificate, np.random.default_rng(3)
    rates = np.array([0.0, 1.0, 1.0, 0.0, 0.0, 2.0])
    n_envs, steps, nodes = 4, 500, 500 * SUBSTEPS + 1
    lo = np.concatenate([cert.plant.a.min(axis=0), cert.plant.b.min(axis=0)])
    hi = np.concatenate([cert.plant.a.max(axis=0), cert.plant.b.max(axis=0)])
    p = np.empty((n_envs, nodes, 6))
    for i in range(n_envs):
        for m in range(6):
            kind = "triangle" if i % 2 == 0 else "random"
            p[i, :, m] = (
                rate_limited(rng, kind, nodes, H / SUBSTEPS, lo[m], hi[m], rates[m])
                if rates[m] > 0
                else (lo[m] if i < 2 else hi[m])
            )
    u = bang_bang(rng, n_envs, steps, cert.u_max)
    B, b_hat, rem = run_open_loop(cert, p[..., :3], p[..., 3:], u, rates)
    assert np.all(B <= b_hat + rem + 1e-9), float(np.max(B - b_hat - rem))


@pytest.mark.parametrize("rate", [1.0, 4.0])
def test_the_slab_widened_by_the_remainder_stays_sound(
    paper_certificate: Certificate, rate: float
) -> None:
    """:mod:`shields.slab` with its error radius ``r_k + R_k`` (the core's integration) bounds
    ``B`` by ``max_P ‖z‖_c + r_k + R_k − 1`` under drift."""
    cert, rng = paper_certificate, np.random.default_rng(5)
    a, b, kh = exo_paths(rng, ["triangle", "random"] * 2, 600, rate)
    u = bang_bang(rng, 4, 600, cert.u_max, kh)
    fine = simulate(a, b, u)
    xs, radius = fine[:, ::SUBSTEPS], radius_of(cert, fine)
    model = EstimatorModel.build(cert, H, eps0_bound=0.0, radius=radius, output_slab=True)
    est = BatchEstimator(model, 4)
    drift = DriftBound.build(cert, H, rate, num_envs=4, radius=radius)
    decays, holds = offset_tables(model)
    y, gaps = xs[..., 0], []
    for k in range(600):
        est.update(y[:, k], y[:, k + 1], u[:, k])
        rem = drift.update(u[:, k], y[:, k], y[:, k + 1])
        offset = est.eps0 * decays.take(est.steps, mode="clip") + holds.take(est.steps, mode="clip")
        xhat = est.vertex_estimates()
        lanes = np.ascontiguousarray(xhat.transpose(2, 1, 0))
        worst = slab_max(lanes, y[:, k + 1], offset + 1.0 + rem, est.slab, cert.composite)
        worst = np.where(worst == -np.inf, cert.norm(xhat).max(axis=1), worst)
        gaps.append(worst + offset + rem - (cert.norm(xs[:, k + 1]) - 1.0))
    assert np.min(gaps) >= -1e-9, float(np.min(gaps))


@settings(max_examples=5, deadline=None, suppress_health_check=FIXTURE_OK)
@given(seed=st.integers(0, 2**31 - 1), rate=st.floats(0.05, 8.0), dt=st.sampled_from([0.01, 0.02]))
def test_bound_holds_at_any_rate(
    paper_certificate: Certificate, seed: int, rate: float, dt
) -> None:
    """The same oracle at drawn rates and periods: ``B ≤ B̂ + R`` at every sample."""
    cert, rng = paper_certificate, np.random.default_rng(seed)
    a, b, kh = exo_paths(rng, ["triangle", "random"], 200, rate, h=dt)
    u = bang_bang(rng, 2, 200, cert.u_max, kh)
    B, b_hat, rem = run_open_loop(cert, a, b, u, rate, h=dt)
    assert np.all(B <= b_hat + rem + 1e-9), float(np.max(B - b_hat - rem))
