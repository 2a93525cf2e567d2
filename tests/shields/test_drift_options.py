"""The drift options of the shield: the mapping to :mod:`shields.drift`, the refusals, and the
shield under a rate-limited stiffness against the true state between samples.

The oracle re-simulates every period from the env's true state at its start
(``info["privileged"]``, tests only), with the period's true stiffness and the force applied,
on :data:`SUBSTEPS` exact sub-steps (matrix exponentials, not the env's own tables).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from scipy.linalg import expm

import safe_exo_env
from safe_exo_env.exo import CERTIFICATE_PATH
from shields import (
    BarrierShield,
    Certificate,
    ShieldConfigError,
    ShieldSettings,
    VectorBarrierShield,
)
from shields.drift import DriftModel
from shields.drift_options import coefficient_rates, drift_model

CERT = Certificate.load(CERTIFICATE_PATH)
H, SUBSTEPS, BE = 0.02, 20, 12.0


def schedule(rate: float) -> dict[str, Any]:
    return {"kh_schedule": {"kind": "rate-limited", "rate": rate}}


# -- the mapping ---------------------------------------------------------------------------
@pytest.mark.parametrize("rate", [0.2, 1.0, 4.0])
def test_kh_rate_bound_is_the_stiffness_rate_on_the_exoskeleton(rate: float) -> None:
    """``|k̇h| ≤ ρ`` moves ``a2 = b2 = kh`` (``me = 1``) at most at ``ρ``: the tables of the
    scalar coefficient bound ``ρ``, one channel ``e_2 (u − y)`` at ``λ`` rate ``ρ/8``."""
    shield = BarrierShield(gym.make("SafeExo-v0"), kh_rate_bound=rate)
    got = shield.core.drift.model
    want = DriftModel.build(CERT, H, rate, radius=1.0, output_error=shield.core.model.output_error)
    assert got.channels == want.channels and got.channels[0].rate == pytest.approx(rate / 8)
    np.testing.assert_array_equal(got.weights, want.weights)
    by_coefficient = BarrierShield(gym.make("SafeExo-v0"), coefficient_rate_bound=rate)
    np.testing.assert_array_equal(by_coefficient.core.drift.model.weights, want.weights)


def test_kh_rate_bound_follows_the_mass_of_the_plant() -> None:
    """With ``me = 2`` the coefficients are ``kh/2``: a stiffness rate ``ρ`` is a coefficient
    rate ``ρ/2``, on a segment of length 4."""
    iface = safe_exo_env.env.SafeExoEnv(me=2.0).shield_interface()
    rates = coefficient_rates(iface, 1.0, None)
    np.testing.assert_allclose(rates, [0.0, 0.5, 0.0, 0.5])


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"kh_rate_bound": -1.0}, r"kh_rate_bound must be a finite number >= 0.*-1\.0"),
        ({"kh_rate_bound": float("nan")}, "kh_rate_bound must be"),
        ({"kh_rate_bound": True}, "kh_rate_bound must be"),
        ({"kh_rate_bound": "fast"}, "kh_rate_bound must be"),
        ({"coefficient_rate_bound": [1.0, -2.0]}, "coefficient_rate_bound must be"),
        ({"coefficient_rate_bound": []}, "coefficient_rate_bound must be"),
        ({"kh_rate_bound": 1.0, "coefficient_rate_bound": 1.0}, "not both"),
        ({"on_inconsistency": "ignore"}, r"on_inconsistency must be one of .*'ignore'"),
    ],
)
def test_bad_rate_options_are_refused_by_name(options: dict, match: str) -> None:
    with pytest.raises(ShieldConfigError, match=match):
        ShieldSettings(**options)


def test_kh_rate_bound_needs_a_declared_segment_parameter() -> None:
    """A plant given explicitly declares no parameter: say to bound the coefficients."""
    plant = safe_exo_env.env.SafeExoEnv().shield_interface().plant
    with pytest.raises(ShieldConfigError, match="coefficient_rate_bound=ρ"):
        BarrierShield(gym.make("SafeExo-v0"), plant=plant, kh_rate_bound=1.0)
    shield = BarrierShield(gym.make("SafeExo-v0"), plant=plant, coefficient_rate_bound=1.0)
    assert len(shield.core.drift.model.channels) == 1


def test_a_drift_the_remainder_cannot_bound_is_refused(third_order_certificate) -> None:
    """drift.py's refusal reaches the user: a moving ``a1``, with how to fix it."""
    cert = third_order_certificate
    from shields.estimator import EstimatorModel
    from shields.interface import ControlInterface, LinearActionMap, ObsOutputMap

    iface = ControlInterface(cert.plant, H, cert.u_max, LinearActionMap(1.0), ObsOutputMap(0))
    model = EstimatorModel.build(cert, H)
    with pytest.raises(ShieldConfigError, match=r"lets a1 drift.*Give 0 as a1's rate"):
        drift_model(model, iface, cert, None, 1.0)
    fixed = drift_model(model, iface, cert, None, [0.0, 1.0, 1.0, 0.0, 0.0, 1.0])
    assert fixed is not None and len(fixed.channels) == 3


# -- no rate: nothing changes ----------------------------------------------------------------
def _trace(shield: Any, steps: int, n: int | None) -> list[tuple]:
    rng = np.random.default_rng(3)
    shield.reset(seed=5)
    rows = []
    for _ in range(steps):
        a = rng.choice([-1.0, 1.0], size=(n or 1, 1)).astype(np.float32)
        info = shield.step(a[0] if n is None else a)[4]["shield"]
        rows.append((np.array(info["applied_action"]).tobytes(), np.array(info["B_hat"]).tobytes()))
    return rows


@pytest.mark.parametrize("n", [None, 4])
def test_a_zero_rate_is_bit_for_bit_the_constant_shield(n: int | None) -> None:
    """``kh_rate_bound=0`` runs the remainder (``R = 0``, nothing moves) and gives the trace of
    the shield without the option, bit for bit: actions and ``B̂``."""

    def make(**kw: Any) -> Any:
        if n is None:
            return BarrierShield(gym.make("SafeExo-v0", kh=12.0), **kw)
        venv = gym.make_vec("SafeExo-v0", num_envs=n, vectorization_mode="vector_entry_point")
        return VectorBarrierShield(venv, **kw)

    zero = make(kh_rate_bound=0.0)
    assert zero.core.drift is not None and zero.core.drift.model.channels == ()
    assert _trace(make(), 400, n) == _trace(zero, 400, n)


# -- against the true state ------------------------------------------------------------------
def _period_maps(kh: float, cache: dict) -> tuple[np.ndarray, np.ndarray]:
    """The exact maps of one sub-step at stiffness ``kh`` (``me = 1``, ``be = 12``)."""
    if kh not in cache:
        aug = np.zeros((3, 3))
        aug[:2, :2] = [[-BE, 1.0], [-kh, 0.0]]
        aug[:2, 2] = [0.0, kh]
        E = expm(aug * (H / SUBSTEPS))
        cache[kh] = (E[:2, :2], E[:2, 2])
    return cache[kh]


def _proposals(kind: str, rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    if kind == "bang-bang":  # long pushes at ±ū, switched at random
        return np.where(rng.random(n) < 0.5, 1.0, -1.0) if k % 60 == 0 else None
    if kind == "square":  # a slow square wave: pushes that would leave Ω_c
        return np.full(n, 1.0 if np.sin(2 * np.pi * k * H / 8.0 + 0.1) >= 0 else -1.0)
    return rng.uniform(-1.0, 1.0, n)


@pytest.mark.parametrize("rate", [0.2, 1.0, 4.0])
def test_rate_limited_stiffness_inside_the_extended_guarantee(rate: float) -> None:
    """SafeExo-v0 with ``kh(t)`` rate-limited at ``ρ`` and ``kh_rate_bound=ρ``: bang-bang,
    square-wave and random proposals; the true state stays in ``Ω_c`` at every sub-step, no
    constraint is violated, ``B̂ + R ≥ B`` at every sample, and the monitor never flags."""
    n, steps, cache = 12, 600, {}
    venv = gym.make_vec(
        "SafeExo-v0", num_envs=n, vectorization_mode="vector_entry_point", **schedule(rate)
    )
    shield = VectorBarrierShield(venv, kh_rate_bound=rate, on_inconsistency="raise")
    rng = np.random.default_rng(int(rate * 10))
    kinds = ["bang-bang", "square", "random"]
    _, info = shield.reset(seed=int(rate * 100))
    x = np.stack(info["privileged"]["x"])
    held = np.zeros(n)
    breaches = violations = backups = below_35 = 0
    worst = -np.inf
    for k in range(steps):
        props = np.empty(n)
        for i, kind in enumerate(kinds):
            p = _proposals(kind, rng, n // 3, k)
            props[i * 4 : (i + 1) * 4] = held[i * 4 : (i + 1) * 4] if p is None else p
        held = props
        _, _, _, _, info = shield.step(props.astype(np.float32)[:, None])
        s = info["shield"]
        u = CERT.u_max * np.clip(s["applied_action"], -1.0, 1.0)
        kh = np.asarray(info["privileged"]["kh"], dtype=float)
        maps = [_period_maps(float(v), cache) for v in kh]  # the period again, finely
        Phi, gam = np.stack([m[0] for m in maps]), np.stack([m[1] for m in maps]) * u[:, None]
        z, fine = x, []
        for _ in range(SUBSTEPS):
            z = np.einsum("nij,nj->ni", Phi, z) + gam
            fine.append(z)
        worst = max(worst, float(CERT.norm(np.concatenate(fine)).max()))
        x = np.stack(info["privileged"]["x"])
        B = CERT.norm(x) - 1.0
        breaches += int((s["B_hat"] < B).sum())
        below_35 += int((s["B_hat"] - s["drift_bound"] < B).sum())
        violations += int((info["cost"] > 0).sum())
        backups += int(s["active"].sum())
    assert worst <= 1.0 + 1e-9, worst
    assert (violations, breaches) == (0, 0)
    assert 0 < backups < n * steps  # the shield acted, and handed control back
    if rate == 4.0:
        assert below_35 > 0, "(35) alone should break here: the remainder is needed"


def test_one_env_and_a_batch_drift_alike() -> None:
    """The one-env path (floats, a remainder of one row) and the batch give the same
    ``drift_bound`` and ``B̂`` on the same episodes."""
    single = BarrierShield(gym.make("SafeExo-v0", **schedule(4.0)), kh_rate_bound=4.0)
    venv = gym.make_vec(
        "SafeExo-v0", num_envs=1, vectorization_mode="vector_entry_point", **schedule(4.0)
    )
    vector = VectorBarrierShield(venv, kh_rate_bound=4.0)
    single.reset(seed=2)
    vector.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(300):
        a = rng.choice([-1.0, 1.0], size=(1, 1)).astype(np.float32)
        s1 = single.step(a[0])[4]["shield"]
        sv = vector.step(a)[4]["shield"]
        assert s1["drift_bound"] == pytest.approx(sv["drift_bound"][0], rel=1e-12, abs=1e-15)
        assert s1["B_hat"] == pytest.approx(sv["B_hat"][0], rel=1e-12, abs=1e-12)
    assert s1["drift_bound"] > 0.0
