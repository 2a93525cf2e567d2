"""The shield's options (ShieldSettings, declared once) and the recipe that builds the core."""

from __future__ import annotations

import dataclasses
import re

import gymnasium as gym
import numpy as np
import pytest

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from shields import BarrierShield, InvalidStateError, ShieldConfigError, VectorBarrierShield
from shields.configure import ShieldSettings


def test_an_unknown_option_is_refused_with_the_valid_ones() -> None:
    with pytest.raises(ShieldConfigError, match=r"unknown shield option\(s\) \['b_uper'\]") as e:
        BarrierShield(gym.make("SafeExo-v0"), b_uper=-0.05)
    for name in (f.name for f in dataclasses.fields(ShieldSettings)):
        assert name in str(e.value)
    with pytest.raises(ShieldConfigError, match="unknown shield option"):
        VectorBarrierShield(gym.make_vec("SafeExo-v0", num_envs=2), bupper=0.0)


@pytest.mark.parametrize(
    ("option", "value", "expected"),
    [
        ("b_upper", "-0.01", "a real number"),
        ("eps0_bound", [1.0], "a real number or None"),
        ("dt", True, "a real number or None"),
        ("always_backup", "false", "True or False"),
        ("output_slab", 0, "True or False or None"),
        ("on_inconsistency", 1, "an instance of str"),
        ("action_map", 1.2, "an instance of LinearActionMap or None"),
        ("output_map", "y", "an instance of ObsOutputMap or None"),
    ],
)
def test_an_option_of_the_wrong_kind_is_refused_naming_it(option, value, expected) -> None:
    message = rf"^{option} must be {expected}, got {re.escape(repr(value))}"
    with pytest.raises(ShieldConfigError, match=message):
        ShieldSettings(**{option: value})
    with pytest.raises(ShieldConfigError, match=message):  # the wrappers' keywords alike
        BarrierShield(gym.make("SafeExo-v0"), **{option: value})


def test_observe_shield_that_is_no_sequence_is_refused_naming_it() -> None:
    with pytest.raises(ShieldConfigError, match="observe_shield must be a sequence of names"):
        ShieldSettings(observe_shield=1.0)


def test_settings_must_be_shield_settings() -> None:
    with pytest.raises(ShieldConfigError, match="settings must be a ShieldSettings"):
        BarrierShield(gym.make("SafeExo-v0"), settings={"b_upper": -0.05})


def test_keywords_override_the_settings_and_the_rest_is_kept() -> None:
    base = ShieldSettings(b_upper=-0.05, b_lower=-0.1, intervention_penalty=0.5)
    env = BarrierShield(gym.make("SafeExo-v0"), settings=base, b_lower=-0.2)
    assert (env.settings.b_upper, env.settings.b_lower) == (-0.05, -0.2)
    assert env.settings.intervention_penalty == 0.5
    assert env.settings.eps0_bound == 0.0  # resolved from the env's interface (starts at rest)
    assert base.b_lower == -0.1  # the caller's settings are not changed
    # the thresholds reach the margin: B̄_eff = min(B̄, −m), B_eff keeps the width
    m = env.core.margin
    assert m.b_upper == min(-0.05, -m.rise) and m.b_lower == pytest.approx(m.b_upper - 0.15)


def test_the_keyword_form_equals_the_settings_form() -> None:
    a = BarrierShield(gym.make("SafeExo-v0"), b_upper=0.0, always_backup=True)
    b = BarrierShield(
        gym.make("SafeExo-v0"), settings=ShieldSettings(b_upper=0.0, always_backup=True)
    )
    assert a.settings == b.settings
    for env in (a, b):
        env.reset(seed=3)
    for _ in range(20):
        ra = a.step(np.array([0.4], np.float32))[4]["shield"]
        rb = b.step(np.array([0.4], np.float32))[4]["shield"]
        assert ra == rb and ra["active"]


def test_gym_make_of_the_spec_rebuilds_the_shield_with_its_options() -> None:
    env = BarrierShield(gym.make("SafeExo-v0"), b_upper=-0.005, b_lower=-0.03)
    again = gym.make(env.spec)
    assert isinstance(again, BarrierShield)
    assert again.settings == env.settings
    assert again.core.margin == env.core.margin


def test_options_that_are_no_mapping_get_the_env_s_own_error() -> None:
    plain = gym.make("SafeExo-v0")
    with pytest.raises(Exception) as expected:
        plain.reset(options=42)
    with pytest.raises(type(expected.value)) as got:
        BarrierShield(gym.make("SafeExo-v0")).reset(options=42)
    assert not isinstance(got.value, AttributeError)
    assert str(got.value) == str(expected.value)


@pytest.mark.parametrize("state", [[np.nan, 0.0], [0.1], "x", [[0.1, np.inf]]])
def test_a_start_state_that_is_no_finite_state_is_refused_by_its_option_name(state) -> None:
    env = BarrierShield(gym.make("SafeExo-v0"))
    with pytest.raises(InvalidStateError, match="reset option 'state'") as e:
        env.reset(options={"state": state})
    assert "X must" not in str(e.value)


def test_shields_of_the_env_s_certificate_share_it_and_its_sdp_values(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With no certificate given, each shield takes the env's own object (not a reload of its
    file): once one shield solved the margin's SDPs on it, the next solves none."""
    import shields.margin as margin

    BarrierShield(gym.make("SafeExo-v0"))
    calls: list[tuple] = []
    original = margin._solve_boundary_rate
    monkeypatch.setattr(margin, "_solve_boundary_rate", lambda *a: calls.append(a) or original(*a))
    a = BarrierShield(gym.make("SafeExo-v0"))
    b = VectorBarrierShield(gym.make_vec("SafeExo-v0", num_envs=2, vectorization_mode="sync"))
    assert a.certificate is b.certificate is a.interface.certificate and not calls
    assert a.core.margin == b.core.margin
