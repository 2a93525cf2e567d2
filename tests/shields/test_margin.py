"""The sampled-data margin against simulated worst cases on the certificate's own plant."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from shields import Certificate, SampledDataError, ShieldConfigError
from shields.estimator import EstimatorModel
from shields.margin import GrowthBounds, sampled_data_margin

FIXTURE_OK = [HealthCheck.function_scoped_fixture]
#: The user's thresholds B̄ and B_ of the tests that do not vary them.
USER = {"b_upper": -0.01, "b_lower": -0.02}


def _margin(cert: Certificate, h: float, growth: GrowthBounds | None = None, **kw):
    return sampled_data_margin(EstimatorModel.build(cert, h), growth=growth, **(USER | kw))


@pytest.fixture(scope="module")
def growth(paper_certificate: Certificate) -> GrowthBounds:
    return GrowthBounds.compute(paper_certificate)


def _boundary(cert: Certificate, count: int) -> np.ndarray:
    th = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    d = np.stack([np.cos(th), 12.0 * np.sin(th)], axis=1)
    return d / cert.norm(d)[:, None]


def _fine_maps(A: np.ndarray, b: np.ndarray, h: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    n = A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = A, b
    E = np.stack([expm(aug * h * m / count) for m in range(1, count + 1)])
    return E[:, :n, :n], E[:, :n, n]


def test_boundary_rate_bounds_the_sampled_growth(paper_certificate: Certificate, growth) -> None:
    """ρ(1) ≥ max over ∂Ω_c, |u| ≤ ū and vertices of d‖x‖_c/dt, and is tight (Shor is exact)."""
    cert = paper_certificate
    X = _boundary(cert, 4000)
    G = cert.composite.gradient(X)
    rates = [
        np.einsum("ti,ij,tj->t", G, A, X) + cert.u_max * np.abs(G @ b)
        for A, b in zip(cert.plant.A, cert.plant.b, strict=True)
    ]
    sampled = float(np.max(rates))
    assert growth.rate_at_boundary >= sampled - 1e-9
    assert growth.rate_at_boundary <= sampled + 1e-3


@pytest.mark.parametrize("h", [0.005, 0.02, 0.05])
def test_nominal_step_from_the_margin_stays_inside(
    paper_certificate: Certificate, growth, h
) -> None:
    """Starting at ‖x‖_c = 1 − m, no held input at any vertex leaves Ω_c within the period."""
    cert = paper_certificate
    m = growth.rise_margin(h)
    X0 = (1.0 - m) * _boundary(cert, 720)
    worst = 0.0
    for A, b in zip(cert.plant.A, cert.plant.b, strict=True):
        P, q = _fine_maps(A, b, h, 20)
        for u in (-cert.u_max, cert.u_max):
            traj = np.einsum("mij,tj->tmi", P, X0) + q[None] * u
            worst = max(worst, float(cert.norm(traj.reshape(-1, 2)).max()))
    assert worst <= 1.0 + 1e-9
    # ... and a margin is needed: from the boundary itself some held input does leave.
    X1 = _boundary(cert, 720)
    A, b = cert.plant.A[-1], cert.plant.b[-1]
    P, q = _fine_maps(A, b, h, 20)
    leave = max(
        float(cert.norm((np.einsum("mij,tj->tmi", P, X1) + q[None] * u).reshape(-1, 2)).max())
        for u in (-cert.u_max, cert.u_max)
    )
    assert leave > 1.0


@settings(max_examples=30, deadline=None, suppress_health_check=FIXTURE_OK)
@given(h=st.sampled_from([0.005, 0.02, 0.05, 0.1]), vertex=st.integers(0, 1))
def test_held_backup_keeps_the_hull_invariant(paper_certificate: Certificate, h, vertex) -> None:
    """From ∂Ω_c, u = k·y_k held for a whole period never leaves Ω_c (σ < 0 at these h)."""
    cert = paper_certificate
    _margin(cert, h)  # accepted
    A, b = cert.plant.A[vertex], cert.plant.b[vertex]
    P, q = _fine_maps(A, b, h, 20)
    X0 = _boundary(cert, 720)
    u = cert.k * X0[:, 0]
    traj = np.einsum("mij,tj->tmi", P, X0) + q[None] * u[:, None, None]
    assert float(cert.norm(traj.reshape(-1, 2)).max()) <= 1.0 + 1e-9


def test_margin_grows_with_the_period_and_long_periods_are_refused(
    paper_certificate: Certificate, growth
) -> None:
    rises = [_margin(paper_certificate, h, growth).rise for h in (0.005, 0.02, 0.05)]
    assert rises == sorted(rises) and rises[0] > 0
    with pytest.raises(SampledDataError, match=r"period h=0.2 s is too long"):
        _margin(paper_certificate, 0.2, growth)


def test_thresholds_are_tightened_not_loosened(paper_certificate: Certificate, growth) -> None:
    m = _margin(paper_certificate, 0.05, growth)
    assert m.b_upper == pytest.approx(min(-0.01, -m.rise))
    assert m.b_upper - m.b_lower == pytest.approx(0.01)
    loose = _margin(paper_certificate, 0.02, growth, b_upper=-0.2, b_lower=-0.3)
    assert (loose.b_upper, loose.b_lower) == (-0.2, -0.3)


def test_the_estimator_s_floor_and_output_error_are_the_model_s(
    paper_certificate: Certificate, growth
) -> None:
    """``d_∞`` and ``ε_y`` are read from the estimator model, the one place they enter."""
    from shields.margin import backup_boundary_rate

    cert = paper_certificate
    model = EstimatorModel.build(cert, 0.02, output_error=0.01)
    m = sampled_data_margin(model, growth=growth, **USER)
    assert m.estimator_floor == model.foh_bound_limit - 1.0
    hold = abs(cert.k) * (cert.output_derivative_bound(1) * 0.02 + 0.01)
    assert m.backup_rate == backup_boundary_rate(cert, hold)
    assert m.backup_rate > _margin(cert, 0.02, growth).backup_rate  # ε_y = 0 holds better
    # a return threshold at or below that floor could never be reached: refused
    with pytest.raises(SampledDataError, match="no room to hand control back"):
        sampled_data_margin(model, b_lower=m.estimator_floor - 1e-3, b_upper=-0.98)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"b_upper": 0.1}, "-1 < b_lower < b_upper <= 0, got b_lower=-0.02, b_upper=0.1"),
        ({"b_lower": -0.005}, "got b_lower=-0.005, b_upper=-0.01"),
        ({"b_lower": -1.0}, "got b_lower=-1.0"),
    ],
)
def test_bad_thresholds(paper_certificate: Certificate, growth, kwargs, match) -> None:
    with pytest.raises(ShieldConfigError, match=match):
        _margin(paper_certificate, 0.02, growth, **kwargs)


@pytest.mark.parametrize("rate", [-0.1, -0.3])
def test_backup_band_is_the_largest_that_keeps_the_rate(paper_certificate, rate: float) -> None:
    from shields.margin import backup_band, backup_boundary_rate

    cert = paper_certificate
    hold = abs(cert.k) * cert.output_derivative_bound(1) * 0.02
    band = backup_band(cert, hold, rate=rate, rtol=1e-3)
    assert band > 0.0
    assert backup_boundary_rate(cert, hold + band) <= rate
    assert backup_boundary_rate(cert, hold + band * (1.0 + 3e-3)) > rate
    # σ is non-decreasing in the deviation: what bisection relies on
    rates = [backup_boundary_rate(cert, hold + d) for d in np.linspace(0.0, 2.0, 9)]
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(rates))


def test_backup_band_needs_a_negative_rate_the_plain_backup_keeps(paper_certificate) -> None:
    from shields.errors import ShieldConfigError
    from shields.margin import backup_band, backup_boundary_rate

    cert = paper_certificate
    with pytest.raises(ShieldConfigError, match="band rate must be finite and < 0"):
        backup_band(cert, 0.1, rate=0.0)
    plain = backup_boundary_rate(cert, 0.1)
    # stricter than the plain backup: no band keeps it, and the error says which rate would
    with pytest.raises(ShieldConfigError, match=f"stricter than the plain backup.*{plain:.4g}"):
        backup_band(cert, 0.1, rate=plain - 0.05)
    assert backup_band(cert, 0.1, rate=plain + 0.05) > 0.0


def test_each_relaxation_is_solved_once_per_certificate(
    paper_certificate: Certificate, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The SDP values live on the certificate: a band's bisection and the growth bounds solve
    each relaxation once per certificate object; a certificate of equal content read afresh
    starts with an empty memo and solves again (the memo belongs to the object, no content is
    hashed), to the same values; a remembered value is what the solver gives; the memo is
    neither saved nor compared."""
    import shields.margin as margin

    calls: list[tuple] = []
    original = margin._solve_boundary_rate
    monkeypatch.setattr(margin, "_solve_boundary_rate", lambda *a: calls.append(a) or original(*a))
    cert = Certificate.from_dict(paper_certificate.to_dict())
    first = margin.backup_band(cert, 0.05, rate=-0.3)
    growth = margin.GrowthBounds.compute(cert)
    solved = [(A.tobytes(), b.tobytes(), r, lin) for _, A, b, r, lin in calls]
    assert len(solved) == len(set(solved))  # no relaxation solved twice on one certificate
    count = len(calls)
    assert margin.backup_band(cert, 0.05, rate=-0.3) == first
    assert margin.GrowthBounds.compute(cert) == growth and len(calls) == count
    other = margin.backup_band(cert, 0.05, rate=-0.35)
    assert len(calls) > count and other < first
    fresh, count = Certificate.from_dict(cert.to_dict()), len(calls)
    assert margin.GrowthBounds.compute(fresh) == growth
    assert len(calls) == count + 2 * len(cert.plant.A)  # r = 1 and r = R_LO at each vertex
    assert all(c[0] is fresh for c in calls[count:])
    _, A, b, r, lin = calls[-1]
    assert original(cert, A, b, r, lin) == margin._boundary_rate(fresh, A, b, r, lin)
    assert cert.to_dict() == paper_certificate.to_dict() and cert != fresh  # identity, as before
