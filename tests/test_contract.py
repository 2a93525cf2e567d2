"""design.md §4: the public names that users and the README rely on, in one place."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
import shields


def test_env_contract() -> None:
    env = gym.make("SafeExo-v0")
    assert env.unwrapped.dt == 0.02
    x0 = np.array([0.2, 1.0])
    obs, info = env.reset(seed=0, options={"state": x0, "kh": 7.0})
    assert obs.dtype == np.float32
    _, _, _, _, info = env.step(env.action_space.sample())
    assert isinstance(info["cost"], float)
    assert set(info["violations"]) >= {"force", "force_rate", "actuator"}
    assert all(isinstance(v, bool) for v in info["violations"].values())
    assert set(info["privileged"]) == {"x", "kh"} and info["privileged"]["kh"] == 7.0


def test_certificate_and_shield_contract(paper_certificate: shields.Certificate) -> None:
    cert = paper_certificate
    assert isinstance(cert.Q, list) and all(isinstance(Q, np.ndarray) for Q in cert.Q)
    assert isinstance(cert.alpha, float) and cert.A0.shape == (2, 2)
    assert cert.norm(np.zeros((3, 2))).shape == (3,)
    env = shields.BarrierShield(gym.make("SafeExo-v0"))
    assert isinstance(env, gym.Wrapper) and isinstance(env.certificate, shields.Certificate)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert {"active", "overridden", "B_hat"} <= set(info["shield"])
    assert isinstance(info["shield"]["B_hat"], float)
    venv = shields.VectorBarrierShield(gym.make_vec("SafeExo-v0", num_envs=2))
    venv.reset(seed=0)
    _, _, _, _, vinfo = venv.step(venv.action_space.sample())
    assert vinfo["shield"]["B_hat"].shape == (2,)
