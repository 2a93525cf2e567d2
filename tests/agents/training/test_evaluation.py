"""Evaluation of a trained policy: the unshielded training is deployed under the shielded arm's
own shield settings (the packaged YAML's ``shield_kwargs``), not ``BarrierShield``'s defaults."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from agents.training.config import make_run_config
from agents.training.envs import make_env


class Push:
    """A policy that always asks for the largest force: the shield overrides it often."""

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return np.ones((len(obs), 1), dtype=np.float32), None


def test_the_unshielded_arm_is_deployed_under_the_shielded_arms_own_settings() -> None:
    from agents.training.config import shielded_arm_shield_kwargs
    from agents.training.evaluation import evaluate
    from shields import BarrierShield

    tuned = shielded_arm_shield_kwargs()
    unshielded = make_run_config("unshielded", 0, eval_episodes=2, max_episode_steps=300)
    shielded = make_run_config("shielded", 0, eval_episodes=2, max_episode_steps=300)
    defaults = make_run_config(
        "unshielded", 0, eval_episodes=2, max_episode_steps=300, shield_kwargs={}
    )
    shield = make_env(unshielded, shielded=True, training=False)
    assert isinstance(shield, BarrierShield)
    for key, value in tuned.items():  # the packaged YAML's band and thresholds
        assert getattr(shield.settings, key) == value
    assert shield.settings != BarrierShield(gym.make("SafeExo-v0")).settings
    deployed = evaluate(Push(), unshielded, shielded=True)
    assert deployed["per_episode"] == evaluate(Push(), shielded, shielded=True)["per_episode"]
    # BarrierShield's own defaults act differently on the same episodes
    other = evaluate(Push(), defaults, shielded=True)
    assert other["interventions_total"] != deployed["interventions_total"]
