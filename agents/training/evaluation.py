"""Evaluation of a trained policy: deterministic episodes on the fixed seeds of a run.

The figures are those of :mod:`agents.training.metrics` (cost, violating steps, task return,
tracking
RMSE, interventions), per episode and aggregated.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.training import metrics
from agents.training.config import RunConfig
from agents.training.envs import make_env


def evaluate(model: Any, config: RunConfig, *, shielded: bool) -> dict[str, Any]:
    """Deterministic-policy evaluation on ``config.eval_seeds``, one episode per seed.

    The episodes run side by side (one batched ``predict`` per step); each env is reset with
    its own seed, so the figures equal those of running the episodes one after another.

    :param model: a stable-baselines3 model (anything with ``predict(obs, deterministic=)``).
    :param config: the run; gives the env and the evaluation seeds.
    :param shielded: evaluate behind ``BarrierShield``.
    :return: :func:`agents.training.metrics.aggregate_episodes` of the episodes, plus ``seeds``
        and
        ``shielded``.
    """
    envs = [make_env(config, shielded=shielded, training=False) for _ in config.eval_seeds]
    try:
        seeds = config.eval_seeds
        obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, seeds, strict=True)])
        logs: list[dict[str, list[Any]]] = [
            {"cost": [], "reward": [], "err": [], "over": []} for _ in envs
        ]
        active = [True] * len(envs)
        while any(active):
            actions, _ = model.predict(obs, deterministic=True)
            for i, env in enumerate(envs):
                if not active[i]:
                    continue
                ob, reward, terminated, truncated, info = env.step(actions[i])
                obs[i] = ob
                log = logs[i]
                log["cost"].append(metrics.step_cost(info))
                log["reward"].append(metrics.task_reward(float(reward), info))
                log["err"].append(float(info["tracking_error"]))
                log["over"].append(metrics.step_overridden(info))
                active[i] = not (terminated or truncated)
    finally:
        for env in envs:
            env.close()
    episodes = [
        metrics.episode_metrics(log["cost"], log["reward"], log["err"], log["over"]) for log in logs
    ]
    result = metrics.aggregate_episodes(episodes)
    result["seeds"] = list(config.eval_seeds)
    result["shielded"] = shielded
    return result
