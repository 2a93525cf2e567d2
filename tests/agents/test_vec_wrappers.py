"""The batched training wrappers: cost penalty and episode totals, against the env's own
counters and the unpenalised env, and the training stack of each path."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import safe_exo_env  # noqa: F401
from agents import SB3VecEnv
from agents.callbacks import EPISODE_KEYS
from agents.config import make_run_config
from agents.envs import make_train_env
from agents.vec_wrappers import (
    SafetyVecMonitor,
    VecCostPenalty,
    VecEpisodeSafetyStats,
    find_wrapper,
)
from shields import VectorBarrierShield

N = 2
TIGHT = {"y_max": 0.05, "max_episode_steps": 100}


def _vec(**kwargs):
    return SB3VecEnv(
        gym.make_vec("SafeExo-v0", num_envs=N, vectorization_mode="vector_entry_point", **kwargs)
    )


def test_penalty_and_episode_totals_match_the_env() -> None:
    plain = _vec(**TIGHT)
    stack = SafetyVecMonitor(
        VecEpisodeSafetyStats(VecCostPenalty(_vec(**TIGHT), 2.5)), info_keywords=EPISODE_KEYS
    )
    for v in (plain, stack):
        v.seed(3)
        v.reset()
    rng = np.random.default_rng(3)
    task, cost, episodes, violating = np.zeros(N), np.zeros(N), 0, 0
    for _ in range(240):
        actions = np.clip(rng.normal(0.0, 1.0, (N, 1)), -1, 1).astype(np.float32)
        _, r, _, _ = plain.step(actions)
        _, rp, done, infos = stack.step(actions)
        c = np.array([i["cost"] for i in infos])
        np.testing.assert_allclose(rp, r - 2.5 * c, rtol=1e-6, atol=1e-6)
        assert [i["task_reward"] for i in infos] == pytest.approx(r.tolist(), rel=1e-6)
        task += r
        cost += c
        for i in np.flatnonzero(done):
            ep = infos[i]["episode"]
            # the env's own counter is an independent oracle for the wrapper's totals
            assert (
                ep["ep_cost"] == pytest.approx(infos[i]["episode_cost"]) == pytest.approx(cost[i])
            )
            assert ep["ep_violating_steps"] == infos[i]["episode_violating_steps"]
            violating += ep["ep_violating_steps"]
            assert ep["ep_task_return"] == pytest.approx(task[i], rel=1e-5)
            assert ep["r"] == pytest.approx(task[i] - 2.5 * cost[i], rel=1e-5)
            task[i] = cost[i] = 0.0
            episodes += 1
    assert episodes == 2 * N
    assert violating > 0  # the checks above covered penalised steps


@pytest.mark.parametrize("arm", ["unshielded", "shielded", "penalty", "lagrangian"])
def test_training_stack_of_each_arm(arm) -> None:
    venv = make_train_env(make_run_config(arm, 0, n_envs=3))
    assert isinstance(venv, SafetyVecMonitor) and venv.num_envs == 3
    sb3 = find_wrapper(venv, SB3VecEnv)
    assert isinstance(sb3.venv, VectorBarrierShield) == (arm == "shielded")
    assert (find_wrapper(venv, VecCostPenalty) is not None) == (arm in ("penalty", "lagrangian"))
    dummy = make_train_env(make_run_config("shielded", 0, n_envs=3, vec_env="dummy"))
    assert isinstance(dummy, DummyVecEnv)
