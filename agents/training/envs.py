"""The envs of one run: the wrapper stack of a training or evaluation env, and the training
vector env.

Training (``RunConfig.vec_env == "vector"``, the default) steps all ``n_envs`` episodes as one
batch: ``gymnasium.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point")``
-> ``VectorBarrierShield`` (shielded arm) -> :class:`agents.SB3VecEnv` ->
:class:`~agents.training.vec_wrappers.VecCostPenalty` (the penalised arms,
:data:`~agents.training.arms.PENALISED_ARMS`; the cost-critic arms read ``info["cost"]``) ->
:class:`~agents.training.vec_wrappers.VecEpisodeSafetyStats` -> ``VecMonitor``. The ``dummy`` path
builds the same stack from single envs in a ``DummyVecEnv`` (``BarrierShield`` ->
:class:`~agents.training.callbacks.CostPenalty` ->
:class:`~agents.training.callbacks.EpisodeSafetyStats` ->
``Monitor``); it serves the training benchmark. Either way the shield sits below every SB3
wrapper, so the policy's actions pass through it in training and evaluation alike, and
sub-env ``i`` is seeded ``seed + i``.

Evaluation uses single envs (:func:`make_env` with ``training=False``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym

from agents.training.arms import PENALISED_ARMS
from agents.training.config import RunConfig


def shield_kwargs(config: RunConfig) -> dict[str, Any]:
    """The shield's keywords for a run's env: the shielded arm's own (the YAML's
    ``shield_kwargs``, which the unshielded arm's config carries for its deployment under the
    shield). A policy trained without the shield is deployed under it as it was trained:
    observing the env alone.

    :param config: the run.
    :return: keyword arguments of ``BarrierShield``.
    """
    kwargs = dict(config.shield_kwargs)
    if config.arm != "shielded":
        kwargs.pop("observe_shield", None)
    return kwargs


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

        env = BarrierShield(env, **shield_kwargs(config))
    if training:
        from stable_baselines3.common.monitor import Monitor

        from agents.training.callbacks import EPISODE_KEYS, CostPenalty, EpisodeSafetyStats

        if config.arm in PENALISED_ARMS:
            env = CostPenalty(env, float(config.penalty_lambda or 0.0))
        env = Monitor(EpisodeSafetyStats(env), info_keywords=EPISODE_KEYS)
    return env


def make_vec_env(config: RunConfig, num_envs: int, *, shielded: bool) -> Any:
    """The run's env as one batch of the native vector env (Gymnasium's API, not yet reset),
    behind ``VectorBarrierShield`` when ``shielded``: the training env's core and the held-out
    curve's env (:mod:`agents.training.eval_curve`).

    :param config: the run; gives the env id, its keyword arguments, the time limit and the
        shield's keyword arguments.
    :param num_envs: sub-envs.
    :param shielded: wrap the batch in ``VectorBarrierShield``.
    :return: the Gymnasium vector env.
    """
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    kwargs = dict(config.env_kwargs)
    if config.max_episode_steps is not None:
        kwargs["max_episode_steps"] = config.max_episode_steps
    gvenv = gym.make_vec(
        config.env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    if shielded:
        from shields import VectorBarrierShield

        gvenv = VectorBarrierShield(gvenv, **shield_kwargs(config))
    return gvenv


def make_train_env(config: RunConfig) -> Any:
    """The training vector env of ``config.n_envs`` envs, seeded ``seed + i`` (see the module
    docstring for the two paths).

    :param config: the run (shielded iff its arm is ``shielded``).
    :return: the SB3 vector env (not yet reset).
    """
    if config.vec_env == "dummy":
        return _make_dummy_train_env(config)
    from agents.training.callbacks import EPISODE_KEYS
    from agents.training.sb3_vec import SB3VecEnv
    from agents.training.vec_wrappers import SafetyVecMonitor, VecCostPenalty, VecEpisodeSafetyStats

    gvenv = make_vec_env(config, config.n_envs, shielded=config.arm == "shielded")
    venv: Any = SB3VecEnv(gvenv)
    if config.arm in PENALISED_ARMS:
        lam = config.penalty_lambda if config.arm == "penalty" else 0.0
        venv = VecCostPenalty(venv, float(lam or 0.0))
    venv = SafetyVecMonitor(VecEpisodeSafetyStats(venv), info_keywords=EPISODE_KEYS)
    venv.seed(config.seed)
    venv.action_space.seed(config.seed)
    return venv


def _make_dummy_train_env(config: RunConfig) -> Any:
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
