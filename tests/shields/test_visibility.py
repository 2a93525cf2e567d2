"""Which wrappers and envs a shield can see through (:mod:`shields.visibility`)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import pytest

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from safe_exo_env.env import SafeExoEnv
from shields.visibility import (
    TRANSPARENT_WRAPPERS,
    opaque_reason,
    runs_elsewhere,
    sub_envs,
    trusted_class,
    wrapper_problem,
)


class Declared(gym.Wrapper):
    shield_transparent = True

    def step(self, action: Any):
        return self.env.step(action)


class KeepsDeclared(Declared):
    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)


class OverridesDeclared(Declared):
    def reset(self, **kwargs: Any):
        return self.env.reset(**kwargs)


class RedeclaresTransparency(OverridesDeclared):
    shield_transparent = True


class OverridesAction(gym.wrappers.TimeLimit):
    def action(self, action: Any) -> Any:
        return action


class OverridesSpace(gym.wrappers.OrderEnforcing):
    @property
    def action_space(self):  # type: ignore[override]
        return self.env.action_space


@pytest.mark.parametrize("cls", TRANSPARENT_WRAPPERS)
def test_an_allow_listed_class_is_trusted_as_itself(cls: type) -> None:
    assert trusted_class(cls) is cls


@pytest.mark.parametrize(
    ("cls", "trusted"),
    [
        (Declared, Declared),
        (KeepsDeclared, Declared),
        (OverridesDeclared, None),
        (RedeclaresTransparency, RedeclaresTransparency),
        (OverridesAction, None),
        (OverridesSpace, None),
        (gym.wrappers.RescaleAction, None),
        (gym.wrappers.vector.DictInfoToList, None),
    ],
)
def test_trust_follows_a_classs_own_methods_not_its_bases(cls: type, trusted: Any) -> None:
    assert trusted_class(cls) is trusted


def test_a_trusted_wrappers_problem_is_none_and_others_are_named() -> None:
    env = gym.make("SafeExo-v0")  # TimeLimit, OrderEnforcing, PassiveEnvChecker
    layer = env
    while layer is not layer.unwrapped:
        assert wrapper_problem(layer) is None
        layer = layer.env
    clipped = gym.wrappers.ClipAction(SafeExoEnv())
    assert wrapper_problem(clipped) == "ClipAction may change actions, observations or the start"
    venv = gym.wrappers.vector.DictInfoToList(gym.make_vec("SafeExo-v0", num_envs=2))
    assert "above the shield" in wrapper_problem(venv)


def test_the_product_envs_are_seen_into() -> None:
    assert opaque_reason(SafeExoEnv()) is None
    sync = gym.vector.SyncVectorEnv([SafeExoEnv] * 2)
    assert opaque_reason(sync) is None
    assert len(sub_envs(sync)) == 2 and not runs_elsewhere(sync)
    native = gym.make_vec("SafeExo-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert sub_envs(native.unwrapped) is None and not runs_elsewhere(native.unwrapped)
    assert sub_envs(SafeExoEnv()) is None
