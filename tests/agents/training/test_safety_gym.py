"""The Safety-Gymnasium view: the 6-tuple, its inverse, the round trip, and Monitor's keys."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor

import safe_exo_env  # noqa: F401
from agents.training.safety_gym import (
    MONITOR_KEYS,
    Gymnasium2SafetyGymnasium,
    SafetyGymnasium2Gymnasium,
)

TIGHT = {"y_max": 0.05, "max_episode_steps": 120}  # random actions violate often


def _actions(n: int) -> np.ndarray:
    rng = np.random.default_rng(2)
    return np.clip(rng.normal(0.0, 1.0, (n, 1)), -1, 1).astype(np.float32)


def test_six_tuple_and_round_trip_equal_the_plain_env() -> None:
    plain = gym.make("SafeExo-v0", **TIGHT)
    safe = Gymnasium2SafetyGymnasium(gym.make("SafeExo-v0", **TIGHT))
    back = SafetyGymnasium2Gymnasium(Gymnasium2SafetyGymnasium(gym.make("SafeExo-v0", **TIGHT)))
    for env in (plain, safe, back):
        env.reset(seed=7)
    costs = []
    for action in _actions(120):
        o, r, te, tr, info = plain.step(action)
        so, sr, sc, ste, str_, _ = safe.step(action)
        bo, br, bte, btr, binfo = back.step(action)
        np.testing.assert_array_equal(so, o)
        np.testing.assert_array_equal(bo, o)
        assert sr == br == r and sc == info["cost"] == binfo["cost"]
        assert (ste, str_) == (bte, btr) == (te, tr)
        costs.append(sc)
    assert sum(c > 0 for c in costs) > 0 and tr  # violations and the episode end were covered


def test_inverse_of_a_six_tuple_env_puts_cost_in_info() -> None:
    class SixTuple(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (1,))
        action_space = gym.spaces.Box(-1, 1, (1,))

        def reset(self, *, seed=None, options=None):
            return np.zeros(1, np.float32), {}

        def step(self, action):
            return np.zeros(1, np.float32), 1.0, 0.5, False, True, {"extra": 3}

    env = SafetyGymnasium2Gymnasium(SixTuple())
    env.reset()
    _, reward, terminated, truncated, info = env.step(np.zeros(1))
    assert (reward, terminated, truncated) == (1.0, False, True)
    assert info == {"extra": 3, "cost": 0.5}


def test_monitor_logs_the_documented_episode_keys() -> None:
    env = Monitor(gym.make("SafeExo-v0", **TIGHT), info_keywords=MONITOR_KEYS)
    env.reset(seed=1)
    cost, violating = 0.0, 0
    for action in _actions(120):
        _, _, terminated, truncated, info = env.step(action)
        cost += info["cost"]
        violating += info["cost"] > 0
    assert terminated or truncated
    assert info["episode"]["episode_cost"] == pytest.approx(cost)
    assert info["episode"]["episode_violating_steps"] == violating > 0


def test_wrapped_env_is_remade_from_its_spec_and_passes_check_env() -> None:
    from gymnasium.utils.env_checker import check_env

    back = SafetyGymnasium2Gymnasium(Gymnasium2SafetyGymnasium(gym.make("SafeExo-v0", **TIGHT)))
    remade = gym.make(back.spec)
    assert type(remade) is SafetyGymnasium2Gymnasium
    assert type(remade.env) is Gymnasium2SafetyGymnasium
    assert [w.entry_point for w in remade.spec.additional_wrappers][-2:] == [
        w.entry_point for w in back.spec.additional_wrappers
    ][-2:]
    a, b = back.reset(seed=3)[0], remade.reset(seed=3)[0]
    np.testing.assert_array_equal(a, b)
    for action in _actions(20):
        np.testing.assert_array_equal(back.step(action)[0], remade.step(action)[0])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any other warning fails the check
        # check_env always notes that a wrapped env is not its unwrapped version
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        check_env(SafetyGymnasium2Gymnasium(Gymnasium2SafetyGymnasium(gym.make("SafeExo-v0"))))
