"""The "shield your own env" example (:mod:`agents.examples.third_order`), shielded explicitly."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.linalg import expm

from agents.examples.third_order import CERTIFICATE_FILE, PLANT_FILE, ThirdOrderEnv
from agents.verification.targets import (
    sync_vector_env,
    third_order_shield,
    third_order_vector_shield,
)
from agents.verification.verify import Policy
from shields import BarrierShield, Certificate, ShieldConfigError, load_problem

BOX = load_problem(PLANT_FILE).plant
A_LO, A_HI = BOX.a.min(axis=0), BOX.a.max(axis=0)
B_LO, B_HI = BOX.b.min(axis=0), BOX.b.max(axis=0)


def canonical(a: np.ndarray) -> np.ndarray:
    return np.array([[-a[0], 1.0, 0.0], [-a[1], 0.0, 1.0], [-a[2], 0.0, 0.0]])


def test_passes_gymnasium_env_checker() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # infinite bounds on y are deliberate
        check_env(ThirdOrderEnv())


def test_knows_nothing_about_shields() -> None:
    env = ThirdOrderEnv()
    assert not hasattr(env, "shield_interface")
    with pytest.raises(ShieldConfigError, match="plant"):
        BarrierShield(env, certificate=CERTIFICATE_FILE)


def test_true_coefficients_are_drawn_inside_the_box() -> None:
    env = ThirdOrderEnv()
    draws = []
    for seed in range(20):
        _, info = env.reset(seed=seed)
        a, b = info["privileged"]["a"], info["privileged"]["b"]
        assert np.all((A_LO <= a) & (a <= A_HI)) and np.all((B_LO <= b) & (b <= B_HI))
        draws.append(a)
    assert np.ptp(np.array(draws), axis=0).min() > 0.0


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")  # b1 = b2 = 0 by design
@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
    st.lists(st.floats(-1.0, 1.0), min_size=20, max_size=20),
    st.sampled_from([0.005, 0.02, 0.05]),
)
def test_samples_match_an_independent_zoh_discretisation(
    where: list[float], actions: list[float], dt: float
) -> None:
    a = A_LO + np.array(where[:3]) * (A_HI - A_LO)
    b = np.array([0.0, 0.0, B_LO[2] + where[3] * (B_HI[2] - B_LO[2])])
    env = ThirdOrderEnv(dt=dt)
    env.reset(seed=0, options={"a": a, "b": b})
    ys = [float(env.step(np.array([u], dtype=np.float32))[4]["y"]) for u in actions]
    disc = signal.cont2discrete(([b[2]], [1.0, *a]), dt, method="zoh")
    u_applied = np.array(actions, dtype=np.float32).astype(float)
    _, y_ref = signal.dlsim((disc[0].ravel(), disc[1], dt), np.append(u_applied, 0.0))
    np.testing.assert_allclose(ys, y_ref.ravel()[1:], rtol=1e-7, atol=1e-10)


def test_a_violation_between_samples_is_caught() -> None:
    a, b = np.array([6.5, 11.2, 5.5]), np.array([0.0, 0.0, 6.3])
    y0, ydot, yddot = 1.99, 1.0, -30.0  # peaks at about 2.008 a third of the way into the step
    x0 = np.array([y0, ydot + a[0] * y0, yddot + a[0] * ydot + a[1] * y0])
    fine = np.array([expm(canonical(a) * t) @ x0 for t in np.linspace(0.0, 0.1, 2001)])
    assert fine[:, 0].max() > 2.0 and fine[-1, 0] < 2.0  # the premise, by an independent oracle
    env = ThirdOrderEnv(dt=0.1, substeps=10)
    env.reset(seed=0, options={"a": a, "b": b, "state": x0})
    obs, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
    assert abs(obs[0]) < 2.0
    assert info["violations"] == {"state": False, "output": True, "actuator": False}
    assert info["cost"] == 1.0


def test_rejects_unknown_options_and_non_finite_actions() -> None:
    env = ThirdOrderEnv()
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"kh": 4.0})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan], dtype=np.float32))


class AggressiveTracker:
    """Unclipped high-gain tracking: asks for more force than the actuator has."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.array([obs[2] + 4.0 * (obs[2] - obs[0])], dtype=np.float32)


@pytest.fixture(scope="module")
def shielded() -> BarrierShield:
    return third_order_shield(ThirdOrderEnv(reference="sine"))


def _run(env, policy, options: dict, steps: int = 300) -> list[dict]:
    obs, info = env.reset(seed=3, options=options)
    infos = [info]
    for _ in range(steps):
        obs, _, _, _, info = env.step(policy(obs))
        infos.append(info)
    return infos


def _starts(cert) -> list[dict]:
    rng = np.random.default_rng(7)
    d = rng.standard_normal(3)
    inside = d / float(cert.norm(d[None])[0]) * 0.97
    return [{"a": A_LO, "b": B_HI}, {"a": A_HI, "b": B_LO, "state": inside}]


@pytest.mark.parametrize("kind", ["aggressive", "random", "bang-bang"])
def test_shielded_runs_are_safe_and_the_bound_holds(shielded: BarrierShield, kind: str) -> None:
    cert = shielded.certificate
    for options in _starts(cert):
        policy = (
            AggressiveTracker()
            if kind == "aggressive"
            else Policy(kind, np.random.default_rng(1), shielded.env.unwrapped.dt, 1.0)
        )
        infos = _run(shielded, policy, options)
        X = np.array([i["privileged"]["x"] for i in infos])
        b_hat = np.array([i["shield"]["B_hat"] for i in infos])
        assert all(i["cost"] == 0.0 for i in infos)
        assert np.all(b_hat >= cert.norm(X) - 1.0 - 1e-9)
        assert cert.norm(X).max() <= 1.0
        applied = np.array([np.ravel(i["shield"]["applied_action"])[0] for i in infos[1:]])
        assert np.all(np.abs(applied) <= 1.0)


def test_unshielded_aggressive_tracker_violates(shielded: BarrierShield) -> None:
    infos = _run(shielded.env, AggressiveTracker(), _starts(shielded.certificate)[0])
    assert sum(i["cost"] > 0.0 for i in infos) > 50
    assert any(i["violations"]["actuator"] for i in infos)


def test_importable_with_its_data_from_any_folder(tmp_path: Path) -> None:
    code = (
        "from agents.examples.third_order import CERTIFICATE_FILE, PLANT_FILE, ThirdOrderEnv\n"
        "from shields import Certificate, load_problem\n"
        "cert = Certificate.load(CERTIFICATE_FILE)\n"
        "cert.require_matches(load_problem(PLANT_FILE).plant, u_max=1.0)\n"
        "env = ThirdOrderEnv()\n"
        "obs, info = env.reset(seed=0)\n"
        "print(cert.n, obs.shape[0], PLANT_FILE.name, CERTIFICATE_FILE.name)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["3", "3", "third_order.toml", "third_order_certificate.json"]


def test_the_shipped_certificate_certifies_the_plant_file() -> None:
    cert = Certificate.load(CERTIFICATE_FILE)
    problem = load_problem(PLANT_FILE)
    cert.require_matches(problem.plant, u_max=problem.spec.u_max)
    assert cert.k == problem.k and np.array_equal(cert.spec.F, problem.spec.F)


def test_a_vector_of_examples_takes_one_row_of_options_per_sub_env() -> None:
    venv = sync_vector_env(lambda: ThirdOrderEnv(reference="sine"), 3)
    a = np.stack([A_LO, A_HI, (A_LO + A_HI) / 2])
    b = np.stack([B_HI, B_LO, B_HI])
    x0 = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3]])
    _, info = venv.reset(seed=[1, 2, 3], options={"a": a, "b": b, "state": x0})
    np.testing.assert_array_equal(info["privileged"]["a"], a)
    np.testing.assert_array_equal(info["privileged"]["b"], b)
    np.testing.assert_array_equal(info["privileged"]["x"], x0)
    # The same as three single envs reset with their own rows.
    for i in range(3):
        single = ThirdOrderEnv(reference="sine")
        obs, _ = single.reset(seed=i + 1, options={"a": a[i], "b": b[i], "state": x0[i]})
        np.testing.assert_array_equal(
            obs, venv.reset(seed=[1, 2, 3], options={"a": a, "b": b, "state": x0})[0][i]
        )
    shield = third_order_vector_shield(venv)
    assert shield.certificate.n == 3 and shield.interface.dt == ThirdOrderEnv().dt
    venv.close()
