"""The configurations of issue 20 that a shield accepted and then let out of ``Ω_c``.

Each is built as the red team built it and shown refused with a named error that says how to
fix it, or warned about (what the shield cannot see), or caught by the run-time monitor.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from safe_exo_env.env import SafeExoEnv
from safe_exo_env.exo import CERTIFICATE_PATH
from shields import BarrierShield, CertificateMismatchError, ShieldConfigError, VectorBarrierShield
from shields.errors import ShieldAssumptionWarning
from shields.monitor import MonitorModel, start_check


def declared(**kwargs: Any):
    return SafeExoEnv(**kwargs).shield_interface()


# -- (2) an interface built for another dt, or other limits ----------------------------------
def test_an_interface_of_another_period_is_refused() -> None:
    with pytest.raises(ShieldConfigError, match=r"says the control period is 0\.05 s"):
        BarrierShield(gym.make("SafeExo-v0", dt=0.05), interface=declared(dt=0.02))
    with pytest.raises(ShieldConfigError, match=r"control period is 0\.02 s"):
        BarrierShield(gym.make("SafeExo-v0"), dt=0.05)


@pytest.mark.parametrize(
    ("limit", "row"), [({"y_max": 0.5}, r"\[2\.0, 0\.0\]"), ({"ydot_max": 1.5}, r"reaches")]
)
def test_an_interface_of_other_limits_still_meets_the_envs_own(limit: dict, row: str) -> None:
    """The limits the env declares are kept beside the interface's: the certificate must
    cover them all."""
    with pytest.raises(CertificateMismatchError, match=row):
        BarrierShield(gym.make("SafeExo-v0", **limit), interface=declared())


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"u_max": 2.0}, r"u_max=2\.0 but the env's actuator limit is u_max=1\.2"),
        ({"starts_at_rest": True}, "does not declare it"),
        ({"reset_state_key": None}, r"reset_state_key=None"),
    ],
)
def test_an_interface_less_conservative_than_the_env_is_refused(change: dict, match: str) -> None:
    class Drifts(SafeExoEnv):  # declares a start anywhere in Ω_c
        def shield_interface(self):
            return dataclasses.replace(super().shield_interface(), starts_at_rest=False)

    iface = dataclasses.replace(declared(), starts_at_rest=False)
    with pytest.raises(ShieldConfigError, match=match):
        BarrierShield(Drifts(), interface=dataclasses.replace(iface, **change))


def test_a_narrower_plant_than_the_envs_is_refused() -> None:
    with pytest.raises(ShieldConfigError, match="does not contain"):
        BarrierShield(gym.make("SafeExo-v0", kh_range=(4.0, 14.0)), interface=declared())
    # a wider one is conservative: refused only because the shipped certificate is narrower
    with pytest.raises(CertificateMismatchError, match="outside the certificate's polytope"):
        BarrierShield(gym.make("SafeExo-v0"), plant=declared(kh_range=(4.0, 14.0)).plant)


# -- (3) wrapper classes are trusted by their own methods ------------------------------------
class RescalingTimeLimit(gym.wrappers.TimeLimit):
    def step(self, action: Any):
        return super().step(np.asarray(action) * 0.5)


class ConfiguredTimeLimit(gym.wrappers.TimeLimit):
    def __init__(self, env: gym.Env) -> None:
        super().__init__(env, max_episode_steps=50)


class Quiet(gym.Wrapper):
    shield_transparent = True


class LoudQuiet(Quiet):
    def step(self, action: Any):
        return self.env.step(np.asarray(action) * 2.0)


def test_a_subclass_that_overrides_step_of_an_allow_listed_wrapper_is_refused() -> None:
    with pytest.raises(ShieldConfigError, match="RescalingTimeLimit sits between the shield"):
        BarrierShield(RescalingTimeLimit(gym.make("SafeExo-v0"), max_episode_steps=100))
    with pytest.raises(ShieldConfigError, match="LoudQuiet overrides a method of its"):
        BarrierShield(LoudQuiet(gym.make("SafeExo-v0")))
    shield = BarrierShield(ConfiguredTimeLimit(Quiet(gym.make("SafeExo-v0"))))
    assert shield.interface.dt == 0.02  # a subclass with the base's own methods is trusted


def test_an_instance_that_replaces_a_method_or_a_space_is_refused() -> None:
    env = gym.wrappers.TimeLimit(gym.make("SafeExo-v0"), max_episode_steps=100)
    env.step = lambda action: env.env.step(action * 0.5)
    with pytest.raises(ShieldConfigError, match="its instance replaces step"):
        BarrierShield(env)
    env = gym.wrappers.TimeLimit(gym.make("SafeExo-v0"), max_episode_steps=100)
    env.action_space = gym.spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32)
    with pytest.raises(ShieldConfigError, match="its action_space differs"):
        BarrierShield(env)


def test_the_refusal_promises_actions_observations_and_the_start() -> None:
    with pytest.raises(ShieldConfigError, match="actions, observations AND the episode's start"):
        BarrierShield(gym.wrappers.ClipAction(gym.make("SafeExo-v0")))


# -- (1) a "transparent" wrapper that sets the start: caught at the first output -------------
class SetsTheStart(gym.Wrapper):
    shield_transparent = True  # a false promise: it moves the start

    def reset(self, **kwargs: Any):
        return self.env.reset(seed=kwargs.get("seed"), options={"state": [0.6, 2.0]})


def test_a_transparent_wrapper_that_sets_the_start_fails_the_first_output_check() -> None:
    shield = BarrierShield(SetsTheStart(gym.make("SafeExo-v0")))
    obs, info = shield.reset(seed=0)
    m = MonitorModel.build(shield.certificate, shield.core.model.output_error)
    y0 = np.array([shield.interface.output_map.to_y(obs)])
    check = start_check(m, y0, None, shield.settings.eps0_bound)  # declared: at rest
    assert not check.ok[0] and check.y[0] == pytest.approx(0.6, abs=1e-6)
    # the shield runs that check itself, and holds the backup for the episode
    assert not info["shield"]["consistent"] and info["shield"]["active"]
    for _ in range(50):
        assert shield.step(np.array([1.0], np.float32))[4]["shield"]["active"]


# -- (4) every sub-env's limits -------------------------------------------------------------
def test_every_sub_env_of_a_sync_vector_env_is_checked() -> None:
    def make(**kwargs: Any):
        return lambda: gym.make("SafeExo-v0", **kwargs)

    with pytest.raises(CertificateMismatchError, match="reaches"):
        VectorBarrierShield(gym.vector.SyncVectorEnv([make(), make(ydot_max=1.5)]))
    with pytest.raises(ShieldConfigError, match=r"sub-env 1's dt attribute"):
        VectorBarrierShield(gym.vector.SyncVectorEnv([make(), make(dt=0.05)]))
    with pytest.raises(ShieldConfigError, match=r"sub-env 2 declares the plant polytope"):
        VectorBarrierShield(
            gym.vector.SyncVectorEnv([make(), make(), make(kh_range=(4.0, 14.0))]),
            interface=declared(),
        )


def test_the_native_vector_envs_one_configuration_is_checked() -> None:
    with pytest.raises(CertificateMismatchError, match="reaches"):
        VectorBarrierShield(
            gym.make_vec("SafeExo-v0", num_envs=3, ydot_max=1.5), certificate=CERTIFICATE_PATH
        )
    with pytest.raises(ShieldConfigError, match=r"the env's dt attribute says"):
        VectorBarrierShield(gym.make_vec("SafeExo-v0", num_envs=3, dt=0.05), interface=declared())


def test_an_async_vector_env_needs_an_interface_and_is_compared_through_call() -> None:
    fns = [lambda: gym.make("SafeExo-v0"), lambda: gym.make("SafeExo-v0", dt=0.05)]
    venv = gym.vector.AsyncVectorEnv(fns)
    try:
        with pytest.raises(ShieldConfigError, match="runs its sub-envs in other processes"):
            VectorBarrierShield(venv)
        with pytest.raises(ShieldConfigError, match=r"sub-env 1's control interface says"):
            VectorBarrierShield(venv, interface=declared())
    finally:
        venv.close()
    venv = gym.vector.AsyncVectorEnv([fns[0], fns[0]])
    try:
        with pytest.warns(ShieldAssumptionWarning, match="It trusts that the interface"):
            shield = VectorBarrierShield(venv, interface=declared())
        assert shield.num_envs == 2
    finally:
        venv.close()


# -- (6) an env the shield cannot see into ---------------------------------------------------
class Forwarding(gym.Env):
    """A plain adapter: forwards attributes to a SafeExo inside, halves the actions."""

    def __init__(self) -> None:
        self.inner = SafeExoEnv()
        self.action_space = self.inner.action_space
        self.observation_space = self.inner.observation_space

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)

    def reset(self, **kwargs: Any):
        return self.inner.reset(**kwargs)

    def step(self, action: Any):
        return self.inner.step(np.asarray(action) * 0.5)


class Borrowing(gym.Env):
    """Borrows the inner env's ``shield_interface`` as an attribute, no ``__getattr__``."""

    def __init__(self) -> None:
        self.inner = SafeExoEnv()
        self.action_space = self.inner.action_space
        self.observation_space = self.inner.observation_space
        self.shield_interface = self.inner.shield_interface
        self.dt = self.inner.dt


@pytest.mark.parametrize(
    ("cls", "why"),
    [(Forwarding, "forwards attribute lookups"), (Borrowing, "shield_interface is SafeExoEnv's")],
)
def test_an_env_that_forwards_its_declaration_needs_an_explicit_interface(cls, why) -> None:
    with pytest.raises(ShieldConfigError, match=f"cannot see into the env: the env: .*{why}"):
        BarrierShield(cls())
    with pytest.warns(ShieldAssumptionWarning, match=f"{why}.*It trusts that the interface"):
        BarrierShield(cls(), interface=declared())


def test_an_adapter_that_holds_an_env_is_warned_about() -> None:
    class Holding(gym.Env):
        def __init__(self) -> None:
            self.inner = SafeExoEnv()
            self.action_space = self.inner.action_space
            self.observation_space = self.inner.observation_space

    with pytest.warns(ShieldAssumptionWarning, match=r"holds another env in inner \(SafeExoEnv\)"):
        BarrierShield(Holding(), interface=declared())
    iface = declared()
    pieces = {k: getattr(iface, k) for k in ("plant", "dt", "u_max", "action_map", "output_map")}
    with pytest.raises(ShieldConfigError, match="Pass interface= explicitly"):
        BarrierShield(Holding(), **pieces)


# -- (7) the configuration replaced after shielding -----------------------------------------
@pytest.mark.parametrize("vector", [False, True])
def test_a_replaced_configuration_is_refused_at_the_next_reset(vector: bool) -> None:
    if vector:
        env = VectorBarrierShield(gym.make_vec("SafeExo-v0", num_envs=2))
    else:
        env = BarrierShield(gym.make("SafeExo-v0"))
    base = env.unwrapped
    env.reset(seed=0)
    base.cfg = dataclasses.replace(base.cfg)  # rebound, but equal: nothing changed
    env.reset(seed=1)
    base.cfg = dataclasses.replace(base.cfg, ydot_max=1.5)
    with pytest.raises(ShieldConfigError, match="declared limits changed since the shield"):
        env.reset(seed=2)


# -- DictInfoToList ---------------------------------------------------------------------------
def test_dict_info_to_list_is_refused_below_the_shield_and_works_above() -> None:
    venv = gym.wrappers.vector.DictInfoToList(gym.make_vec("SafeExo-v0", num_envs=2))
    with pytest.raises(ShieldConfigError, match=r"DictInfoToList\(VectorBarrierShield\(env\)\)"):
        VectorBarrierShield(venv)
    above = gym.wrappers.vector.DictInfoToList(
        VectorBarrierShield(gym.make_vec("SafeExo-v0", num_envs=2))
    )
    above.reset(seed=0)
    _, _, _, _, infos = above.step(np.zeros((2, 1), np.float32))
    assert len(infos) == 2 and all(info["shield"]["episode_steps"] == 1 for info in infos)
