"""The PI anchor: the tracker row by row, its evaluation under the shielded arm's shield equal
to an episode loop written out here, cached, and left out (not fatal) when it fails."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from agents.comparison import anchors
from agents.comparison.anchors import PIBatch, PITracker, pi_anchor
from agents.training.config import make_run_config, shielded_arm_shield_kwargs
from shields import BarrierShield


def test_a_batch_runs_one_tracker_per_row() -> None:
    env = gym.make("SafeExo-v0")
    batch = PIBatch(2, env)
    single = [PITracker.for_env(env), PITracker.for_env(env)]
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
        actions, state = batch.predict(obs, deterministic=True)
        assert state is None and actions.shape == (2, 1)
        for i in range(2):
            assert actions[i] == pytest.approx(single[i](obs[i]))


def _loop(seeds: list[int], steps: int) -> tuple[list[float], list[float]]:
    """The PI under the YAML's shield, one episode per seed, the task reward summed."""
    env = BarrierShield(
        gym.make("SafeExo-v0", max_episode_steps=steps), **shielded_arm_shield_kwargs()
    )
    returns, costs = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        pi = PITracker.for_env(env)
        total, cost, done = 0.0, 0.0, False
        while not done:
            obs, _, terminated, truncated, info = env.step(pi(obs))
            total += info["shield"]["raw_reward"]
            cost += info["cost"]
            done = terminated or truncated
        returns.append(total)
        costs.append(cost)
    return returns, costs


def test_the_anchor_is_the_pi_under_the_shielded_arms_shield_and_is_cached(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    configs = [
        make_run_config(
            "shielded", s, eval_episodes=2, eval_seed_base=10_000 + 2 * s, max_episode_steps=150
        )
        for s in (0, 1)
    ]
    lines: list[str] = []
    result = pi_anchor(tmp_path, configs, lines.append)
    assert sorted(result) == [0, 1] and len(lines) == 1
    for config in configs:
        returns, costs = _loop(config.eval_seeds, 150)
        episodes = result[config.seed]["per_episode"]
        assert [e["task_return"] for e in episodes] == pytest.approx(returns)
        assert [e["cost"] for e in episodes] == costs == [0.0, 0.0]
        assert result[config.seed]["seeds"] == config.eval_seeds
    # a second call reads anchors.json: nothing is evaluated again
    import agents.training.evaluation

    monkeypatch.setattr(agents.training.evaluation, "evaluate", lambda *a, **k: pytest.fail("ran"))
    assert pi_anchor(tmp_path, configs, lines.append) == result and len(lines) == 1


def test_a_failing_anchor_is_left_out_with_a_line(tmp_path: Path, monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("no certificate")

    monkeypatch.setattr("agents.training.envs.make_env", broken)
    lines: list[str] = []
    config = make_run_config("shielded", 0, eval_episodes=1, max_episode_steps=10)
    assert pi_anchor(tmp_path, [config], lines.append) == {}
    assert lines == [
        f"anchor {anchors.PI_ANCHOR}: the PI tracker under the shield on the evaluation episodes",
        f"anchor {anchors.PI_ANCHOR} failed (RuntimeError: no certificate); left out",
    ]
