"""``SafeExo-v0``: the human-exoskeleton Gymnasium environment that exposes only ``u`` and ``y``.

Importing the package registers the env id with Gymnasium::

    import gymnasium as gym
    import safe_exo_env  # noqa: F401

    env = gym.make("SafeExo-v0")                 # single env (TimeLimit of 1000 steps = 20 s)
    envs = gym.make_vec("SafeExo-v0", num_envs=64)  # native batched numpy vector env
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from safe_exo_env.env import SafeExoEnv
from safe_exo_env.errors import (
    EnvConfigError,
    InvalidActionError,
    InvalidResetOptionError,
    SafeExoError,
)
from safe_exo_env.references import REFERENCES
from safe_exo_env.schedules import KhSchedule
from safe_exo_env.vector import SafeExoVectorEnv

ENV_ID = "SafeExo-v0"
#: 20 s at the default 50 Hz control rate.
MAX_EPISODE_STEPS = 1000

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="safe_exo_env.env:SafeExoEnv",
        vector_entry_point="safe_exo_env.vector:SafeExoVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )

__all__ = [
    "ENV_ID",
    "MAX_EPISODE_STEPS",
    "REFERENCES",
    "EnvConfigError",
    "InvalidActionError",
    "InvalidResetOptionError",
    "KhSchedule",
    "SafeExoEnv",
    "SafeExoError",
    "SafeExoVectorEnv",
]
