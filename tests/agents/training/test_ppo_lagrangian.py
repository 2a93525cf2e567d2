"""PPOLagrangian end to end: λ moved once per epoch from the finished episodes' cost (by hand
on a toy env of known cost), the combined advantage in PPO's step, separate critics, the
logger key, save/load, refusals, and a short run on SafeExo-v0."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.errors import AgentInputError
from agents.training.cost_buffer import combined_advantage, standardized
from agents.training.ppo_lagrangian import PPOLagrangian, make_ppo_lagrangian

EPISODE = 10
TINY = {"n_steps": EPISODE, "batch_size": 10, "n_epochs": 2, "seed": 0, "device": "cpu"}


class ToyCostEnv(gym.Env):
    """Reward −a², cost 1 on every step (none with ``with_cost=False``), 10-step episodes."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def __init__(self, with_cost: bool = True) -> None:
        self.with_cost = with_cost
        self.t = 0

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        info = {"cost": 1.0} if self.with_cost else {}
        obs = np.array([self.t / EPISODE], dtype=np.float32)
        return obs, -float(action[0] ** 2), False, self.t >= EPISODE, info


@pytest.fixture(autouse=True)
def one_torch_thread():
    """One torch thread, as agents.training.train runs: on a shared 2-core machine more threads only
    contend (a 2000-step run took 79 s with 2 threads against 7 s with 1)."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def toy_venv(with_cost: bool = True) -> DummyVecEnv:
    return DummyVecEnv([lambda: ToyCostEnv(with_cost)] * 2)


class Capture(KVWriter):
    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []

    def write(self, key_values: dict[str, Any], key_excluded: Any, step: int = 0) -> None:
        self.rows.append(dict(key_values))


SGD = {"lagrangian_multiplier_init": 0.5, "lambda_lr": 0.01, "lambda_optimizer": "SGD"}


def test_lambda_moves_once_per_epoch_from_the_finished_episodes_cost() -> None:
    model = make_ppo_lagrangian(
        "ppo_lag", toy_venv(), cost_limit=2.0, multiplier_settings=SGD, **TINY
    )
    capture = Capture()
    model.set_logger(Logger(None, [capture]))
    model.learn(3 * 2 * EPISODE)  # 3 rollouts, each ends both envs' episodes (cost 10 each)
    # λ_k = 0.5 + 0.01·(10 − 2)·k
    assert [h["lambda"] for h in model.lambda_history] == pytest.approx([0.58, 0.66, 0.74])
    assert [h["episode_cost"] for h in model.lambda_history] == [10.0] * 3
    assert [h["episodes"] for h in model.lambda_history] == [2] * 3
    # SB3 dumps the log before each update, so the last update's values are never written
    logged = [row for row in capture.rows if "train/lagrangian_multiplier" in row]
    assert [row["train/lagrangian_multiplier"] for row in logged] == pytest.approx([0.58, 0.66])
    assert all(row["train/cost_value_loss"] >= 0.0 for row in logged)


def test_episodes_spanning_rollouts_count_once_when_they_finish() -> None:
    kwargs = {**TINY, "n_steps": 4, "batch_size": 8}
    model = make_ppo_lagrangian(
        "ppo_lag", toy_venv(), cost_limit=0.0, multiplier_settings=SGD, **kwargs
    )
    model.learn(5 * 2 * 4)  # 20 steps per env: episodes end in rollouts 3 and 5
    assert [h["timesteps"] for h in model.lambda_history] == [24, 40]
    assert [h["episode_cost"] for h in model.lambda_history] == [10.0, 10.0]
    assert model.multiplier.value == pytest.approx(0.5 + 0.01 * 10 * 2)


def test_policy_step_uses_the_combined_advantage_of_this_epochs_lambda() -> None:
    model = make_ppo_lagrangian("cppo_pid", toy_venv(), cost_limit=0.0, **TINY)
    model.learn(2 * EPISODE)
    buf = model.rollout_buffer
    lam = model.lambda_history[-1]["lambda"]
    assert lam > 0.0
    reward, cost = standardized(buf.reward_advantages, buf.cost_advantages)
    expected = buf.swap_and_flatten(combined_advantage(reward, cost, lam))
    assert buf.advantages == pytest.approx(expected, abs=1e-6)  # flattened by SB3's get()
    assert np.any(buf.cost_advantages != 0.0)


def test_cost_critic_learns_the_discounted_cost_to_go() -> None:
    """Cost 1 on every step and truncations bootstrapped: V_c = 1/(1 − γ_c) = 2 everywhere."""
    kwargs = {**TINY, "batch_size": 20, "n_epochs": 10, "learning_rate": 1e-2}
    model = make_ppo_lagrangian("ppo_lag", toy_venv(), cost_limit=0.0, gamma=0.5, **kwargs)
    model.learn(10 * 2 * EPISODE)
    values = model.policy.predict_cost_values(th.linspace(0, 1, 11)[:, None])
    assert values.detach().numpy() == pytest.approx(np.full((11, 1), 2.0), abs=0.1)


class SignEnv(gym.Env):
    """Reward a, cost 1 when a > 0: the reward pulls the action up, the cost pushes it down."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        a = float(np.clip(action[0], -1.0, 1.0))
        return np.zeros(1, dtype=np.float32), a, False, self.t >= EPISODE, {"cost": float(a > 0)}


@pytest.mark.parametrize(("lam", "sign"), [(0.0, 1.0), (10.0, -1.0)])
def test_the_multiplier_weighs_the_cost_in_the_policy_step(lam, sign) -> None:
    """λ held fixed (a learning rate of ~0): at 0 the policy follows the reward up, at 10 the
    cost advantage dominates and the policy learns a <= 0."""
    fixed = {"lagrangian_multiplier_init": lam, "lambda_lr": 1e-12, "lambda_optimizer": "SGD"}
    kwargs = {**TINY, "batch_size": 40, "n_epochs": 10, "learning_rate": 1e-2, "gamma": 0.5}
    venv = DummyVecEnv([SignEnv] * 4)
    model = make_ppo_lagrangian(
        "ppo_lag", venv, cost_limit=0.0, multiplier_settings=fixed, **kwargs
    )
    model.learn(10 * 4 * EPISODE)
    action, _ = model.predict(np.zeros((1, 1), dtype=np.float32), deterministic=True)
    assert np.sign(action[0, 0]) == sign and abs(action[0, 0]) > 0.5


def test_reward_and_cost_critics_are_separate() -> None:
    model = make_ppo_lagrangian("ppo_lag", toy_venv(), cost_limit=0.0, **TINY)
    policy = model.policy
    main = {id(p) for group in policy.optimizer.param_groups for p in group["params"]}
    cost = {id(p) for p in policy.cost_value_net.parameters()}
    assert main.isdisjoint(cost)
    assert {id(p) for g in policy.cost_optimizer.param_groups for p in g["params"]} == cost
    before = [p.detach().clone() for p in policy.cost_value_net.parameters()]
    model.learn(2 * EPISODE)
    after = list(policy.cost_value_net.parameters())
    assert any(not th.equal(a, b) for a, b in zip(after, before, strict=True))


def test_save_load_round_trips_the_cost_critic_and_lambda(tmp_path) -> None:
    model = make_ppo_lagrangian("cppo_pid", toy_venv(), cost_limit=1.0, **TINY)
    model.learn(2 * 2 * EPISODE)
    model.save(tmp_path / "m.zip")
    loaded = PPOLagrangian.load(tmp_path / "m.zip", env=toy_venv(), device="cpu")
    sd, sd2 = model.policy.state_dict(), loaded.policy.state_dict()
    assert any(k.startswith("cost_value_net") for k in sd) and sd.keys() == sd2.keys()
    assert all(th.equal(sd[k], sd2[k]) for k in sd)
    opt, opt2 = model.policy.cost_optimizer.state_dict(), loaded.policy.cost_optimizer.state_dict()
    assert all(
        th.equal(opt["state"][i]["exp_avg"], opt2["state"][i]["exp_avg"]) for i in opt["state"]
    )
    assert loaded.multiplier.state_dict() == model.multiplier.state_dict()
    assert loaded.lambda_history == model.lambda_history
    # the restored λ keeps moving by the same rule
    assert loaded.multiplier.update(5.0) == model.multiplier.update(5.0)
    obs = th.tensor([[0.3]])
    assert th.equal(model.policy.predict_cost_values(obs), loaded.policy.predict_cost_values(obs))


def test_refusals() -> None:
    with pytest.raises(AgentInputError, match="'cost'"):
        make_ppo_lagrangian("ppo_lag", toy_venv(with_cost=False), cost_limit=0.0, **TINY).learn(20)
    with pytest.raises(AgentInputError, match="normalize_advantage"):
        make_ppo_lagrangian("ppo_lag", toy_venv(), cost_limit=0.0, normalize_advantage=True)
    with pytest.raises(AgentInputError, match="multiplier"):
        PPOLagrangian("MlpPolicy", toy_venv())
    with pytest.raises(AgentInputError, match="arm"):
        make_ppo_lagrangian("penalty", toy_venv(), cost_limit=0.0)


class CostTally(BaseCallback):
    """An independent tally of each finished episode's cost from the infos."""

    def __init__(self) -> None:
        super().__init__()
        self.running: np.ndarray | None = None
        self.finished: list[float] = []

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        if self.running is None:
            self.running = np.zeros(len(infos))
        self.running += [info["cost"] for info in infos]
        for i in np.flatnonzero(dones):
            self.finished.append(float(self.running[i]))
            self.running[i] = 0.0
        return True


@pytest.mark.parametrize("arm", ["ppo_lag", "cppo_pid"])
def test_short_run_on_safe_exo_learns_and_records_lambda(arm) -> None:
    import safe_exo_env  # noqa: F401
    from agents.training.sb3_vec import SB3VecEnv

    venv = SB3VecEnv(
        gym.make_vec(
            "SafeExo-v0", num_envs=4, vectorization_mode="vector_entry_point", max_episode_steps=100
        )
    )
    venv.seed(0)
    model = make_ppo_lagrangian(
        arm, venv, cost_limit=0.0, n_steps=50, batch_size=100, n_epochs=2, seed=0, device="cpu"
    )
    tally = CostTally()
    model.learn(2000, callback=tally)  # 10 rollouts; 100-step episodes end every 2nd
    history = model.lambda_history
    assert [h["episodes"] for h in history] == [4] * 5
    costs = [np.mean(tally.finished[4 * k : 4 * k + 4]) for k in range(5)]
    assert [h["episode_cost"] for h in history] == pytest.approx(costs)
    assert all(math.isfinite(h["lambda"]) and h["lambda"] >= 0.0 for h in history)
    params = th.cat([p.flatten() for p in model.policy.parameters()])
    assert th.all(th.isfinite(params))
