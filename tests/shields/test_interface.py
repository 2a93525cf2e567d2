"""Reading an env's interface and its declarations (:mod:`shields.interface`)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from safe_exo_env.env import SafeExoEnv
from shields import ShieldConfigError
from shields.errors import ShieldAssumptionWarning
from shields.interface import (
    DeclarationWatch,
    LinearActionMap,
    read_declarations,
    resolve_interface,
)


def test_each_sub_env_is_read_as_it_is() -> None:
    sync = gym.vector.SyncVectorEnv(
        [lambda: gym.make("SafeExo-v0"), lambda: gym.make("SafeExo-v0", dt=0.05)]
    )
    decls = read_declarations(sync)
    assert [d.label for d in decls] == ["sub-env 0", "sub-env 1"]
    assert [d.dt for d in decls] == [0.02, 0.05]
    assert [d.interface.dt for d in decls] == [0.02, 0.05]
    native = read_declarations(gym.make_vec("SafeExo-v0", num_envs=3))
    assert len(native) == 1 and native[0].label == "the env"
    plain = read_declarations(gym.make("CartPole-v1"))
    assert plain[0].interface is None


def test_the_limits_of_every_sub_env_are_kept() -> None:
    sync = gym.vector.SyncVectorEnv(
        [SafeExoEnv, lambda: SafeExoEnv(ydot_max=24.0)], observation_mode="different"
    )
    rows = resolve_interface(sync).limits
    own = SafeExoEnv().shield_interface().limits
    slower = SafeExoEnv(ydot_max=24.0).shield_interface().limits  # |ẏ| ≤ 24: its own row
    np.testing.assert_array_equal(rows, [own[0], own[1], slower[1]])
    iface = dataclasses.replace(SafeExoEnv().shield_interface(), limits=None)
    np.testing.assert_array_equal(resolve_interface(SafeExoEnv(), interface=iface).limits, own)


def test_sub_envs_with_other_maps_are_refused() -> None:
    sync = gym.vector.SyncVectorEnv(
        [SafeExoEnv, lambda: SafeExoEnv(u_max=1.5)], observation_mode="different"
    )
    with pytest.raises(ShieldConfigError, match="sub-env 1 declares another action_map"):
        resolve_interface(sync)


def test_restated_maps_through_a_wrapper_warn_what_the_shield_trusts() -> None:
    own = SafeExoEnv().shield_interface()
    env = gym.wrappers.RescaleAction(SafeExoEnv(), 0.0, 1.0)
    with pytest.warns(ShieldAssumptionWarning, match=r"RescaleAction may change.*It trusts"):
        iface = resolve_interface(
            env, action_map=LinearActionMap(2.4, -1.2), output_map=own.output_map
        )
    assert iface.action_map == LinearActionMap(2.4, -1.2) and iface.dt == own.dt


def test_the_watch_re_reads_only_what_was_rebound(monkeypatch: pytest.MonkeyPatch) -> None:
    env = SafeExoEnv()
    watch = DeclarationWatch(env)
    calls = []
    original = SafeExoEnv.shield_interface

    def counted(self):
        calls.append(1)
        return original(self)

    monkeypatch.setattr(SafeExoEnv, "shield_interface", counted)
    for _ in range(5):
        watch.check()
    assert calls == []  # nothing rebound: no declaration read
    env.cfg = dataclasses.replace(env.cfg)
    watch.check()
    assert calls == [1]  # rebound to an equal configuration: read once, accepted
    env.dt = 0.05
    with pytest.raises(ShieldConfigError, match="the env's declared dt changed"):
        watch.check()


def test_a_sub_env_that_declares_nothing_needs_the_pieces() -> None:
    class Silent(SafeExoEnv):
        shield_interface = None  # type: ignore[assignment]

    sync = gym.vector.SyncVectorEnv([SafeExoEnv, Silent])
    with pytest.raises(ShieldConfigError, match="has no shield_interface\\(\\), so pass plant"):
        resolve_interface(sync)
