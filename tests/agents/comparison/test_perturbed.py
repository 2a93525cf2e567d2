"""The perturbed env of the robustness table: it simulates the true plant, declares the
shipped one, and its sensor noise is of the stated size, seeded per episode."""

from __future__ import annotations

import numpy as np
import pytest

from agents.comparison.perturbed import PerturbedExoVectorEnv
from agents.errors import AgentInputError
from safe_exo_env.vector import SafeExoVectorEnv
from shields import VectorBarrierShield
from shields.errors import ShieldError


def _roll(venv, seeds, steps: int, action: float = 0.3):
    obs, _ = venv.reset(seed=seeds)
    out = []
    for _ in range(steps):
        obs, _, _, _, info = venv.step(np.full((len(seeds), 1), action, dtype=np.float32))
        out.append((obs.copy(), info))
    return out


def test_the_true_stiffness_is_simulated_and_the_shipped_one_declared() -> None:
    venv = PerturbedExoVectorEnv(3, kh_range=(3.0, 12.0), kh=3.0, max_episode_steps=50)
    (_, info), *_ = _roll(venv, [1, 2, 3], 1)
    assert info["privileged"]["kh"].tolist() == [3.0, 3.0, 3.0]
    shipped = SafeExoVectorEnv(1).shield_interface()
    declared = venv.shield_interface()
    assert declared.plant.same_polytope(shipped.plant) and declared.certificate is not None
    VectorBarrierShield(venv)  # the shield certifies the plant it is told about
    # told the truth, the product refuses: its certificate does not cover kh = 3
    with pytest.raises(ShieldError):
        VectorBarrierShield(SafeExoVectorEnv(3, kh_range=(3.0, 12.0), kh=3.0))
    # the same episode of the unperturbed env at kh = 3 moves the same way
    plain = SafeExoVectorEnv(3, kh_range=(3.0, 12.0), kh=3.0, max_episode_steps=50)
    for (a, _), (b, _) in zip(_roll(venv, [1, 2, 3], 20), _roll(plain, [1, 2, 3], 20), strict=True):
        assert np.array_equal(a, b)


def test_sensor_noise_has_the_stated_size_and_is_seeded_per_episode() -> None:
    sd = 0.02
    venv = PerturbedExoVectorEnv(16, y_noise=sd, max_episode_steps=400)
    steps = _roll(venv, list(range(100, 116)), 300)
    y_max = venv.cfg.y_max
    errors = np.array([obs[:, 0] - info["y"] / y_max for obs, info in steps])
    assert abs(errors.mean()) < 3 * sd / np.sqrt(errors.size)
    assert errors.std() == pytest.approx(sd, rel=0.05)
    # episode 105's noise does not depend on the episodes beside it
    alone = PerturbedExoVectorEnv(1, y_noise=sd, max_episode_steps=400)
    mine = np.array([obs[0, 0] for obs, _ in _roll(alone, [105], 300)])
    assert np.array_equal(mine, np.array([obs[5, 0] for obs, _ in steps]))
    with pytest.raises(AgentInputError, match="y_noise must be a finite float >= 0"):
        PerturbedExoVectorEnv(1, y_noise=-0.1)
