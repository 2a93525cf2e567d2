"""The drift remainder against the true state of a finely simulated plant whose coefficients move.

The oracle integrates ``ẋ = A(p(t)) x + b(p(t)) u`` with classical Runge-Kutta on sub-steps of
``h / SUBSTEPS``, the coefficients linear within each sub-step and rate-limited; it never uses
the bound's own tables.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck

from shields import Certificate, ShieldCore
from shields.drift import DriftBound
from shields.estimator import BatchEstimator, EstimatorModel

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


def run_open_loop(cert, a, b, u, rate, *, horizon=None, substeps=SUBSTEPS):
    """``B`` of the true state, ``B̂`` (35) and ``R`` at every sample, for open-loop inputs."""
    fine = simulate(a, b, u, substeps=substeps)
    xs = fine[:, ::substeps]
    radius = radius_of(cert, fine)
    n_envs, steps = u.shape
    est = BatchEstimator(
        EstimatorModel.build(cert, H, eps0_bound=0.0, radius=radius, output_slab=False), n_envs
    )
    est.reset(eps0=0.0)
    drift = DriftBound.build(cert, H, rate, num_envs=n_envs, radius=radius, horizon=horizon)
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
    B, b_hat, rem = run_open_loop(cert, a, b, u, rate)
    assert np.all(B <= b_hat + rem + 1e-9), float(np.max(B - b_hat - rem))
    assert np.all(rem >= 0.0)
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
    core = ShieldCore(cert, H, u_max=cert.u_max, num_envs=n_envs, eps0_bound=0.0, output_slab=False)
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
