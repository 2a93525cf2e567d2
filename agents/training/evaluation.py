"""Evaluation of a policy: deterministic episodes on fixed env seeds, all as one batch.

One path serves every evaluation: :func:`run_episodes` runs one episode per seed side by side
on a Gymnasium vector env (one batched ``predict`` and one batched env step per step), so the
final evaluation of a run (:func:`evaluate`), the held-out curve
(:mod:`agents.training.eval_curve`), the anchors and the robustness table count an episode
the same way. The figures are those of :mod:`agents.training.metrics` (cost, violating steps,
task return, tracking RMSE, interventions), per episode and aggregated.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.errors import AgentInputError
from agents.training import metrics
from agents.training.config import RunConfig
from agents.training.envs import make_vec_env


def run_episodes(model: Any, venv: Any, seeds: Sequence[int]) -> list[metrics.EpisodeMetrics]:
    """Run one deterministic episode per seed, all as one batch of a Gymnasium vector env.

    Sub-env ``i`` is reset with ``seeds[i]``; an episode's figures cover its steps up to its
    end (a sub-env that ends early keeps stepping, uncounted, until the last one ends).

    :param model: anything with ``predict(obs, deterministic=True)``.
    :param venv: a Gymnasium vector env of ``len(seeds)`` sub-envs (possibly shielded), in
        ``NEXT_STEP`` autoreset (the native env's default), whose step infos are those of the
        step itself.
    :param seeds: the episodes' env seeds.
    :return: the figures of each episode (:func:`agents.training.metrics.episode_metrics`).
    :raises AgentInputError: for a vector env of another size or autoreset mode.
    """
    from gymnasium.vector import AutoresetMode

    n = len(seeds)
    mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if getattr(venv, "num_envs", None) != n or mode != AutoresetMode.NEXT_STEP:
        raise AgentInputError(
            f"run_episodes needs a NEXT_STEP vector env of {n} sub-envs (one per seed), got "
            f"{getattr(venv, 'num_envs', None)} sub-envs in autoreset mode {mode!r}"
        )
    obs, _ = venv.reset(seed=[int(s) for s in seeds])
    costs, rewards, errors, overridden = [], [], [], []
    length = np.zeros(n, dtype=int)
    alive = np.ones(n, dtype=bool)
    while alive.any():
        actions, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = venv.step(actions)
        costs.append(np.asarray(info["cost"], dtype=float))
        rewards.append(metrics.task_rewards(reward, info))
        errors.append(np.asarray(info["tracking_error"], dtype=float))
        shield = info.get("shield")
        overridden.append(
            np.asarray(shield["overridden"], dtype=bool) if shield else np.zeros(n, dtype=bool)
        )
        length += alive
        alive &= ~(np.asarray(terminated) | np.asarray(truncated))
    columns = [np.stack(c) for c in (costs, rewards, errors, overridden)]
    return [metrics.episode_metrics(*(c[: length[i], i] for c in columns)) for i in range(n)]


def evaluate(model: Any, config: RunConfig, *, shielded: bool) -> dict[str, Any]:
    """Deterministic-policy evaluation on ``config.eval_seeds``, one episode per seed.

    The episodes run as one batch of the native vector env (:func:`run_episodes`), each
    sub-env reset with its own seed, so the figures equal those of running the episodes one
    after another on single envs (a test checks it against such a loop).

    :param model: a stable-baselines3 model (anything with ``predict(obs, deterministic=)``).
    :param config: the run; gives the env and the evaluation seeds.
    :param shielded: evaluate behind ``VectorBarrierShield`` with the run's shield settings.
    :return: :func:`agents.training.metrics.aggregate_episodes` of the episodes, plus ``seeds``
        and ``shielded``.
    """
    seeds = list(config.eval_seeds)
    venv = make_vec_env(config, len(seeds), shielded=shielded)
    try:
        episodes = run_episodes(model, venv, seeds)
    finally:
        venv.close()
    result = metrics.aggregate_episodes(episodes)
    result["seeds"] = seeds
    result["shielded"] = shielded
    return result
