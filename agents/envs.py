"""The envs of one run: the wrapper stack of a training or evaluation env, and the training
``DummyVecEnv``.

Wrapper order (innermost first): the base env -> ``BarrierShield`` (when shielded) -> for
training only, :class:`~agents.callbacks.CostPenalty` (penalty arm) ->
:class:`~agents.callbacks.EpisodeSafetyStats` -> ``Monitor``. The shield therefore sits below
every SB3 wrapper, so the policy's actions pass through it in training and evaluation alike.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym

from agents.config import RunConfig


def make_env(config: RunConfig, *, shielded: bool, training: bool) -> gym.Env:
    """One env of a run.

    :param config: the run; gives the env id, its keyword arguments, the time limit, the
        shield's keyword arguments and the arm.
    :param shielded: wrap the env in ``BarrierShield``.
    :param training: add the training wrappers (penalty, safety stats, ``Monitor``).
    :return: the env (not yet reset).
    """
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    kwargs = dict(config.env_kwargs)
    if config.max_episode_steps is not None:
        kwargs["max_episode_steps"] = config.max_episode_steps
    env = gym.make(config.env_id, **kwargs)
    if shielded:
        from shields import BarrierShield

        env = BarrierShield(env, **dict(config.shield_kwargs))
    if training:
        from stable_baselines3.common.monitor import Monitor

        from agents.callbacks import EPISODE_KEYS, CostPenalty, EpisodeSafetyStats

        if config.arm == "penalty":
            env = CostPenalty(env, float(config.penalty_lambda or 0.0))
        env = Monitor(EpisodeSafetyStats(env), info_keywords=EPISODE_KEYS)
    return env


def make_train_env(config: RunConfig) -> Any:
    """The training ``DummyVecEnv`` of ``config.n_envs`` envs, seeded ``seed + i``.

    :param config: the run (shielded iff its arm is ``shielded``).
    :return: the vector env.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    def factory(rank: int) -> Callable[[], gym.Env]:
        def build() -> gym.Env:
            env = make_env(config, shielded=config.arm == "shielded", training=True)
            env.action_space.seed(config.seed + rank)
            return env

        return build

    venv = DummyVecEnv([factory(i) for i in range(config.n_envs)])
    venv.seed(config.seed)
    return venv
