"""The batched training wrappers: cost penalty and episode totals, against the env's own
counters and the unpenalised env, and the training stack of each path."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import safe_exo_env  # noqa: F401
from agents import SB3VecEnv
from agents.errors import AgentInputError
from agents.training import metrics
from agents.training.callbacks import EPISODE_KEYS
from agents.training.config import make_run_config
from agents.training.envs import make_train_env
from agents.training.vec_wrappers import (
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


@pytest.mark.parametrize(
    "arm", ["unshielded", "shielded", "penalty", "penalty_pid", "ppo_lag", "cppo_pid"]
)
def test_training_stack_of_each_arm(arm) -> None:
    venv = make_train_env(make_run_config(arm, 0, n_envs=3))
    assert isinstance(venv, SafetyVecMonitor) and venv.num_envs == 3
    sb3 = find_wrapper(venv, SB3VecEnv)
    assert isinstance(sb3.venv, VectorBarrierShield) == (arm == "shielded")
    assert (find_wrapper(venv, VecCostPenalty) is not None) == (arm in ("penalty", "penalty_pid"))
    dummy = make_train_env(make_run_config("shielded", 0, n_envs=3, vec_env="dummy"))
    assert isinstance(dummy, DummyVecEnv)


class _ScriptedVecEnv(VecEnv):
    """Replays random rewards, dones and infos (cost, and a shield's report or none), with
    episodes ending at different steps in different envs."""

    def __init__(self, n: int, steps: int, shielded: bool, seed: int) -> None:
        space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        super().__init__(n, space, space)
        rng = np.random.default_rng(seed)
        self.script = []
        for _ in range(steps):
            rewards = rng.normal(size=n).astype(np.float32)
            dones = rng.random(n) < 0.15
            infos: list[dict[str, Any]] = []
            for _ in range(n):
                info: dict[str, Any] = {"cost": float(rng.choice([0.0, 0.0, rng.random()]))}
                if shielded:
                    info["shield"] = {
                        "overridden": bool(rng.random() < 0.3),
                        "raw_reward": float(rng.normal()),
                    }
                infos.append(info)
            self.script.append((rewards, dones, infos))
        self.t = 0

    def reset(self) -> np.ndarray:
        return np.zeros((self.num_envs, 1), dtype=np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        pass

    def step_wait(self) -> tuple[Any, ...]:
        rewards, dones, infos = self.script[self.t]
        self.t += 1
        # fresh dicts: the wrappers write into them
        fresh = [{k: dict(v) if isinstance(v, dict) else v for k, v in i.items()} for i in infos]
        return self.reset(), rewards.copy(), dones.copy(), fresh

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [None] * self.num_envs

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        pass

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any) -> list:
        return [None] * self.num_envs

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * self.num_envs


@pytest.mark.parametrize("penalty", [None, 0.0, 1.5])
@pytest.mark.parametrize("shielded", [False, True])
def test_wrappers_equal_the_per_env_rules_of_agents_metrics(penalty, shielded) -> None:
    """Per env and step, with the rules of :mod:`agents.training.metrics` applied one env at a
    time
    (the single-env wrappers' way), whatever the mix of finished and running envs."""
    n, steps = 5, 120
    inner = _ScriptedVecEnv(n, steps, shielded, seed=7)
    stack: Any = inner if penalty is None else VecCostPenalty(inner, penalty)
    stack = VecEpisodeSafetyStats(stack)
    stack.reset()
    totals = {k: [0.0] * n for k in ("cost", "violating", "interventions", "task")}
    finished = 0
    for t in range(steps):
        raw, dones, raw_infos = inner.script[t]
        _, rewards, got_dones, infos = stack.step(np.zeros((n, 1), dtype=np.float32))
        np.testing.assert_array_equal(got_dones, dones)
        for i in range(n):
            reward = float(raw[i])
            task = metrics.task_reward(reward, raw_infos[i])
            cost = metrics.step_cost(raw_infos[i])
            if penalty is not None:
                assert infos[i]["task_reward"] == task
                assert rewards[i] == np.float32(reward - penalty * cost)
                assert rewards.dtype == np.float32
            else:
                assert "task_reward" not in infos[i] and rewards[i] == raw[i]
            totals["cost"][i] += cost
            totals["violating"][i] += int(cost > 0.0)
            totals["interventions"][i] += int(metrics.step_overridden(raw_infos[i]))
            totals["task"][i] += task
            if dones[i]:
                finished += 1
                ep = {k: infos[i][k] for k in EPISODE_KEYS}
                assert ep == {
                    "ep_cost": totals["cost"][i],
                    "ep_violating_steps": totals["violating"][i],
                    "ep_interventions": totals["interventions"][i],
                    "ep_task_return": totals["task"][i],
                }
                assert [type(v) for v in ep.values()] == [float, int, int, float]
                for k in totals:
                    totals[k][i] = 0.0
            else:
                assert not set(EPISODE_KEYS) & set(infos[i])
    assert finished > 2 * n


def test_wrappers_refuse_a_bad_cost() -> None:
    inner = _ScriptedVecEnv(2, 1, False, seed=0)
    inner.script[0][2][1]["cost"] = -1.0
    with pytest.raises(AgentInputError, match="info\\['cost'\\] must be a finite float >= 0"):
        VecEpisodeSafetyStats(inner).step(np.zeros((2, 1), dtype=np.float32))
