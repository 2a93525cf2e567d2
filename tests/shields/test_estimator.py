"""The sampled-data estimator against the true state of a finely simulated plant."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from shields import Certificate, ShieldConfigError
from shields.estimator import (
    BatchEstimator,
    EstimatorModel,
    estimate_matrix,
    foh_filter_matrices,
    offset_tables,
)
from shields.plant import canonical_form

SUBSTEPS = 40
FIXTURE_OK = [HealthCheck.function_scoped_fixture]


def _true_plant(cert: Certificate, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A point of the coefficient polytope: a convex combination of its vertices."""
    w = weights / weights.sum()
    return w @ cert.plant.a, w @ cert.plant.b


def _inputs(kind: str, rng: np.random.Generator, steps: int, h: float, u_max: float) -> np.ndarray:
    t = np.arange(steps) * h
    if kind == "random":
        return rng.uniform(-u_max, u_max, steps)
    if kind == "bang-bang":
        switches = rng.random(steps) < 0.05
        return u_max * np.where(np.cumsum(switches) % 2 == 0, 1.0, -1.0)
    omega = rng.uniform(0.2, 3.0)
    return u_max * np.sin(omega * t + rng.uniform(0, 2 * np.pi))


def simulate(
    a: np.ndarray, b: np.ndarray, x0: np.ndarray, u: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """States at the samples and on a fine grid, u held over each period (exact ZOH)."""
    A, bu, _ = canonical_form(a, b)
    n = A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = A, bu
    # Stacked maps to every sub-sample of a period: x(τ_m) = P_m x_k + q_m u_k.
    Es = np.stack([expm(aug * h * m / SUBSTEPS) for m in range(1, SUBSTEPS + 1)])
    P, q = Es[:, :n, :n], Es[:, :n, n]
    x = x0.copy()
    samples, fine = [x.copy()], [x[None].copy()]
    for uk in u:
        sub = P @ x + q * uk
        fine.append(sub)
        x = sub[-1]
        samples.append(x.copy())
    return np.array(samples), np.concatenate(fine)


def _radius(cert: Certificate, fine: np.ndarray) -> float:
    """Hypothesis of the bound: the state stays within radius·Ω_c (this sets Ÿ).

    ``min_j ‖x‖_{Q_j} ≥ ‖x‖_c`` (each Ω_pj lies in Ω_c) is a cheap upper bound on the fine
    grid; 5% covers the peaks between its points.
    """
    quad = np.stack(
        [np.sqrt(np.einsum("ti,ij,tj->t", fine, np.linalg.inv(Q), fine)) for Q in cert.Q]
    )
    return max(1.0, 1.05 * float(quad.min(axis=0).max()))


def _run(
    cert: Certificate,
    seed: int,
    kind: str,
    h: float,
    steps: int,
    noise: float = 0.0,
    rest: bool = False,
) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = cert.n
    weights = rng.random(cert.plant.n_vertices) ** 3  # near a vertex as often as inside
    a, b = _true_plant(cert, weights)
    d = rng.normal(size=n)
    x0 = d / float(cert.norm(d)) * (0.0 if rest else rng.uniform(0.0, 1.0))
    u = _inputs(kind, rng, steps, h, cert.u_max)
    xs, fine = simulate(a, b, x0, u, h)
    radius = _radius(cert, fine)
    model = EstimatorModel.build(
        cert,
        h,
        eps0_bound=0.0 if rest else max(1.0, float(cert.norm(x0))),
        radius=radius,
        output_error=noise,
        output_slab=True,
    )
    est = BatchEstimator(model, 1)
    # What the estimator measures: the true output plus an error of at most `noise`.
    y_meas = xs[:, 0] + noise * rng.choice([-1.0, 1.0], size=len(xs)) * rng.random(len(xs))
    M_true = estimate_matrix(cert.A0, cert.a_hat, a[None], b[None])[0]
    b_hat, xhat_true = [est.barrier_bound()[0]], [M_true @ est.theta[0]]
    b_slab = [est.barrier_bound(y_meas[:1])[0]]
    for k in range(steps):
        est.update(np.array([y_meas[k]]), np.array([y_meas[k + 1]]), np.array([u[k]]))
        b_hat.append(est.barrier_bound()[0])
        b_slab.append(est.barrier_bound(y_meas[k + 1 : k + 2])[0])
        xhat_true.append(M_true @ est.theta[0])
    step = expm(cert.A0 * h)
    eps = [x0]
    for _ in range(steps):
        eps.append(step @ eps[-1])
    eps = np.array(eps)
    return {
        "B": cert.norm(xs) - 1.0,
        "B_hat": np.array(b_hat),
        "B_hat_slab": np.array(b_slab),
        "track_err": cert.norm(xs - np.array(xhat_true) - eps),
        "foh": model.foh_table[np.minimum(np.arange(steps + 1), len(model.foh_table) - 1)],
    }


CASES = st.tuples(
    st.integers(0, 2**31 - 1),
    st.sampled_from(["random", "bang-bang", "sine"]),
    st.sampled_from([0.005, 0.01, 0.02, 0.05]),
)


@settings(max_examples=25, deadline=None, suppress_health_check=FIXTURE_OK)
@given(case=CASES)
def test_barrier_bound_holds_on_the_exoskeleton(paper_certificate: Certificate, case) -> None:
    seed, kind, h = case
    r = _run(paper_certificate, seed, kind, h, steps=round(4.0 / h))
    assert np.all(r["B_hat"] >= r["B"] - 1e-12), float(np.min(r["B_hat"] - r["B"]))


@settings(max_examples=25, deadline=None, suppress_health_check=FIXTURE_OK)
@given(case=CASES)
def test_true_parameter_estimate_tracks_the_state(paper_certificate: Certificate, case) -> None:
    """x = x̂(true) + e^{A0 t} ε0 up to the first-order-hold error bound d_k (Lemma 1)."""
    seed, kind, h = case
    r = _run(paper_certificate, seed, kind, h, steps=round(4.0 / h))
    assert np.all(r["track_err"] <= r["foh"] + 1e-9), float(np.max(r["track_err"] - r["foh"]))


@settings(max_examples=15, deadline=None, suppress_health_check=FIXTURE_OK)
@given(case=CASES, noise=st.sampled_from([1e-4, 1e-3, 1e-2]))
def test_bound_holds_with_a_noisy_sensor(paper_certificate: Certificate, case, noise) -> None:
    """With ``output_error = ε_y`` the bound covers any measurement error up to ε_y."""
    seed, kind, h = case
    r = _run(paper_certificate, seed, kind, h, steps=round(3.0 / h), noise=noise)
    assert np.all(r["B_hat"] >= r["B"] - 1e-12)
    assert np.all(r["track_err"] <= r["foh"] + 1e-9)


@pytest.mark.parametrize("kind", ["random", "bang-bang", "sine"])
@pytest.mark.parametrize("h", [0.005, 0.05])
def test_vertices_of_the_stiffness_interval(paper_certificate: Certificate, kind, h) -> None:
    cert = paper_certificate
    for vertex in range(cert.plant.n_vertices):
        rng = np.random.default_rng(vertex)
        a, b = cert.plant.a[vertex], cert.plant.b[vertex]
        steps = round(3.0 / h)
        u = _inputs(kind, rng, steps, h, cert.u_max)
        x0 = np.array([0.5, 3.0])
        xs, fine = simulate(a, b, x0, u, h)
        radius = _radius(cert, fine)
        est = BatchEstimator(EstimatorModel.build(cert, h, radius=radius), 1)
        for k in range(steps):
            est.update(np.array([xs[k, 0]]), np.array([xs[k + 1, 0]]), np.array([u[k]]))
            assert est.barrier_bound()[0] >= cert.norm(xs[k + 1]) - 1.0 - 1e-12


@settings(max_examples=10, deadline=None, suppress_health_check=FIXTURE_OK)
@given(case=CASES)
def test_third_order_box_plant(third_order_certificate: Certificate, case) -> None:
    seed, kind, h = case
    r = _run(third_order_certificate, seed, kind, h, steps=round(3.0 / h))
    assert np.all(r["B_hat"] >= r["B"] - 1e-12)
    assert np.all(r["track_err"] <= r["foh"] + 1e-9)


def test_filter_discretisation_matches_an_ode_solver(paper_certificate: Certificate) -> None:
    """(9) with u held and y linear between samples, against scipy's adaptive integrator."""
    A0, h = paper_certificate.A0, 0.05
    Phi, G = foh_filter_matrices(A0, h)
    n = A0.shape[0]
    theta0 = np.array([0.3, -0.2, 0.1, 0.4])
    y0, y1, u = 0.7, -0.4, 0.9

    def rhs(t: float, th: np.ndarray) -> np.ndarray:
        y = y0 + (y1 - y0) * t / h
        return np.concatenate([A0.T @ th[:n] + np.eye(n)[0] * y, A0.T @ th[n:] + np.eye(n)[0] * u])

    sol = solve_ivp(rhs, (0, h), theta0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Phi @ theta0 + G @ [y0, y1, u], sol.y[:, -1], atol=1e-11)


def test_estimate_obeys_the_luenberger_form(paper_certificate: Certificate) -> None:
    """x̂ = M θ satisfies x̂̇ = A0 x̂ + b_y y + b_u u (Lemma 1, (12)) at every vertex."""
    cert = paper_certificate
    M = estimate_matrix(cert.A0, cert.a_hat, cert.plant.a, cert.plant.b)
    rng = np.random.default_rng(0)
    n = cert.n
    F = np.zeros((2 * n, 2 * n))
    F[:n, :n] = F[n:, n:] = cert.A0.T
    for _ in range(5):
        theta, y, u = rng.normal(size=2 * n), rng.normal(), rng.normal()
        theta_dot = F @ theta + np.concatenate([np.eye(n)[0] * y, np.eye(n)[0] * u])
        for i, Mi in enumerate(M):
            b_y = cert.a_hat - cert.plant.a[i]
            np.testing.assert_allclose(
                Mi @ theta_dot, cert.A0 @ (Mi @ theta) + b_y * y + cert.plant.b[i] * u, atol=1e-9
            )


def test_batch_rows_are_independent_and_reset(paper_certificate: Certificate) -> None:
    model = EstimatorModel.build(paper_certificate, 0.02)
    batch, single = BatchEstimator(model, 3), BatchEstimator(model, 1)
    rng = np.random.default_rng(1)
    for _ in range(50):
        y0, y1, u = rng.normal(size=(3, 3))
        batch.update(y0, y1, u)
        single.update(y0[1:2], y1[1:2], u[1:2])
    np.testing.assert_array_equal(batch.barrier_bound()[1], single.barrier_bound()[0])
    batch.reset(np.array([True, False, False]))
    assert batch.barrier_bound()[0] == pytest.approx(0.0)  # θ = 0, ε̄0 = 1
    assert np.all(batch.theta[0] == 0) and np.any(batch.theta[1] != 0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"h": 0.0}, "period h must be finite and > 0, got 0.0"),
        ({"h": float("nan")}, "period h must be finite"),
        ({"h": 0.02, "eps0_bound": -1.0}, "eps0_bound must be finite and >= 0, got -1.0"),
        ({"h": 0.02, "radius": 0.0}, "radius must be finite and > 0, got 0.0"),
        ({"h": 0.02, "output_error": -1e-3}, "output_error must be finite and >= 0, got -0.001"),
    ],
)
def test_bad_estimator_options(paper_certificate: Certificate, kwargs, match) -> None:
    h = kwargs.pop("h")
    with pytest.raises(ShieldConfigError, match=match):
        EstimatorModel.build(paper_certificate, h, **kwargs)
    with pytest.raises(ShieldConfigError, match="num_envs must be >= 1, got 0"):
        BatchEstimator(EstimatorModel.build(paper_certificate, 0.02), 0)


@pytest.mark.parametrize("eps0", [0.0, 0.5, 1.0, 3.0])
@pytest.mark.parametrize("dt", [0.005, 0.05])
def test_offset_tables_are_the_time_varying_part_and_their_tails_bound_the_rest(
    paper_certificate: Certificate, eps0: float, dt: float
) -> None:
    """``ε̄0 e^{−αkh} + d_k − 1`` of (35), recomputed from the model's own pieces."""
    model = EstimatorModel.build(paper_certificate, dt, eps0_bound=eps0)
    decays, holds = offset_tables(model)
    K = len(decays) - 1
    foh = model.foh_table
    k = np.arange(K + 5000)
    exact_decay = np.exp(-paper_certificate.alpha * dt * k)
    exact_hold = foh[np.minimum(k, len(foh) - 1)] - 1.0
    np.testing.assert_allclose(decays[:K], exact_decay[:K], rtol=1e-12, atol=0)
    np.testing.assert_allclose(holds[:K], exact_hold[:K], rtol=0, atol=1e-15)
    assert np.all(exact_decay[K:] <= decays[-1] * (1 + 1e-12))
    assert np.all(exact_hold[K:] <= holds[-1])
    assert max(1.0, eps0) * decays[-1] <= 1e-16 or K >= 250_000
    # The estimator indexes the tables by its step counter, clipped to the tails.
    est = BatchEstimator(model, 1)
    est.steps[:] = K + 10**6
    assert est.barrier_bound()[0] == pytest.approx(eps0 * decays[-1] + holds[-1], abs=0.0)


def test_each_episode_may_bring_its_own_initial_error_bound(paper_certificate: Certificate) -> None:
    """A start the user set has a known ``‖x(0)‖_c``: that env's ``ε̄0`` is that norm."""
    model = EstimatorModel.build(paper_certificate, 0.02, eps0_bound=0.0)
    est = BatchEstimator(model, 3)
    est.reset(np.array([True, True, True]), np.array([0.0, 0.4, 1.0]))
    np.testing.assert_allclose(est.barrier_bound(), [0.0, 0.4, 1.0] + model.foh_table[0] - 1.0)
    est.reset(np.array([False, True, False]))  # back to the model's own bound
    assert est.eps0.tolist() == [0.0, 0.0, 1.0]
    with pytest.raises(ShieldConfigError, match="eps0 must lie in"):
        est.reset(None, 1.5)


@settings(max_examples=25, deadline=None, suppress_health_check=FIXTURE_OK)
@given(case=CASES, noise=st.sampled_from([0.0, 1e-3, 1e-2]), rest=st.booleans())
def test_the_output_slab_is_sound_and_never_looser(
    paper_certificate: Certificate, case, noise: float, rest: bool
) -> None:
    """B ≤ B̂ narrowed by the measured output ≤ (35), against the true state, with a noisy
    sensor, from rest (ε̄0 = 0) and from anywhere in Ω_c."""
    seed, kind, h = case
    r = _run(paper_certificate, seed, kind, h, steps=round(3.0 / h), noise=noise, rest=rest)
    assert np.all(r["B_hat_slab"] >= r["B"] - 1e-12), float(np.min(r["B_hat_slab"] - r["B"]))
    assert np.all(r["B_hat_slab"] <= r["B_hat"] + 1e-12)


def test_the_output_slab_is_much_tighter_from_rest(paper_certificate: Certificate) -> None:
    """The point of it: from rest, the slack B̂ − B of (35) is mostly the vertices'
    disagreement, which the measured output removes."""
    slack, slack_slab = [], []
    for seed in range(6):
        r = _run(paper_certificate, seed, "sine", 0.02, steps=300, rest=True)
        slack.append(np.mean(r["B_hat"] - r["B"]))
        slack_slab.append(np.mean(r["B_hat_slab"] - r["B"]))
    assert np.mean(slack_slab) < 0.5 * np.mean(slack)


@settings(max_examples=8, deadline=None, suppress_health_check=FIXTURE_OK)
@given(case=CASES)
def test_the_output_slab_on_the_third_order_box_plant(
    third_order_certificate: Certificate, case
) -> None:
    """16 vertices (120 edges), n = 3: sound and never looser there too."""
    seed, kind, h = case
    r = _run(third_order_certificate, seed, kind, h, steps=round(2.0 / h))
    assert np.all(r["B_hat_slab"] >= r["B"] - 1e-12)
    assert np.all(r["B_hat_slab"] <= r["B_hat"] + 1e-12)


def test_the_output_slab_is_on_by_default_only_for_few_vertices(
    paper_certificate: Certificate, third_order_certificate: Certificate
) -> None:
    assert EstimatorModel.build(paper_certificate, 0.02).output_slab
    assert not EstimatorModel.build(third_order_certificate, 0.02).output_slab
    assert not EstimatorModel.build(paper_certificate, 0.02, output_slab=False).output_slab


@pytest.mark.parametrize("which", ["paper", "third_order"])
@pytest.mark.parametrize("num_envs", [1, 4])
def test_barrier_bound_is_35_in_a_new_array_every_call(
    request: pytest.FixtureRequest, which: str, num_envs: int
) -> None:
    """``B̂ = max_i ‖M_i θ‖_c + ε̄0 e_k + c_k`` (tables clipped at their tails), recomputed here
    plainly; each call returns an array of its own, which later steps leave alone (the core
    hands it out in ``info["shield"]`` without a copy)."""
    cert: Certificate = request.getfixturevalue(f"{which}_certificate")
    model = EstimatorModel.build(cert, 0.02)
    est = BatchEstimator(model, num_envs)
    decays, holds = offset_tables(model)
    K = len(decays) - 1
    rng = np.random.default_rng(3)
    handed_out = []
    for t in range(60):
        est.update(*rng.normal(0.0, 0.3, (3, num_envs)))
        if t % 17 == 5:
            est.reset(rng.random(num_envs) < 0.5, rng.uniform(0.0, 1.0, num_envs))
        if t == 30:
            est.steps += K  # past the tables
        got = est.barrier_bound()
        xhat = (est.theta @ model.M.T).reshape(-1, cert.n)
        worst = cert.norm(xhat).reshape(num_envs, cert.plant.n_vertices).max(axis=1)
        k = np.minimum(est.steps, K)
        np.testing.assert_allclose(
            got, worst + est.eps0 * decays[k] + holds[k], rtol=1e-12, atol=1e-12
        )
        handed_out.append((got, got.copy()))
    assert all(np.array_equal(a, b) for a, b in handed_out)
    assert len({id(a) for a, _ in handed_out}) == len(handed_out)
