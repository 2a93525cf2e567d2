"""PPO-Lagrangian: the multiplier's update rules (against hand-computed values and their
defining properties), d = 0 without NaN, and the arm end to end on a tiny run."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.errors import AgentInputError
from agents.training.config import (
    DEFAULT_COST_LIMIT,
    DEFAULT_HYPERPARAMS,
    lagrangian_settings,
    load_hyperparams,
    make_run_config,
)
from agents.training.lagrangian import LagrangianCallback, LagrangianSettings, Multiplier
from agents.training.train import RunTask, execute_task

TINY = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}
#: Settings of the hand computations, independent of the YAML.
HAND = LagrangianSettings(
    update="pid",
    lambda_init=0.0,
    lambda_max=100.0,
    kp=0.1,
    ki=0.01,
    kd=0.01,
    ema_alpha_p=0.95,
    ema_alpha_d=0.95,
    d_delay=10,
    lr=0.05,
)


def packaged(**changes) -> LagrangianSettings:
    """The packaged YAML's settings with ``changes``."""
    return dataclasses.replace(lagrangian_settings(), **changes)


def test_pid_update_hand_computed() -> None:
    m = Multiplier(HAND, cost_limit=25.0)
    # J = 125: Δ = 100; I = 1; P = 0.05·100 = 5; EMA(J) = 6.25, D = 6.25 - 0
    assert m.update(125.0) == pytest.approx(0.1 * 5 + 1 + 0.01 * 6.25)
    # J = 25: Δ = 0; I = 1; P = 0.95·5 = 4.75; EMA(J) = 0.95·6.25 + 1.25 = 7.1875; D = 7.1875
    assert m.update(25.0) == pytest.approx(0.1 * 4.75 + 1 + 0.01 * 7.1875)


def test_gradient_update_hand_computed_and_projected() -> None:
    m = Multiplier(
        dataclasses.replace(HAND, update="gradient", lr=0.1, lambda_max=3.0), cost_limit=5.0
    )
    assert m.update(15.0) == pytest.approx(1.0)
    assert m.update(35.0) == pytest.approx(3.0)  # 1 + 3 = 4, clipped to λ_max
    assert m.update(0.0) == pytest.approx(2.5)
    for _ in range(10):
        m.update(0.0)
    assert m.value == 0.0  # never negative


@settings(max_examples=60, deadline=None)
@given(
    costs=st.lists(st.floats(0, 1000, allow_nan=False), min_size=1, max_size=40),
    limit=st.sampled_from([0.0, 25.0]),
    rule=st.sampled_from(["pid", "gradient"]),
)
def test_multiplier_stays_finite_and_in_bounds(costs, limit, rule) -> None:
    # d = 0 included: nothing divides by d (OmniSafe issue #384 reports a NaN there)
    m = Multiplier(packaged(update=rule), cost_limit=limit)
    for c in costs:
        lam = m.update(c)
        assert math.isfinite(lam) and 0.0 <= lam <= m.settings.lambda_max


def test_multiplier_grows_above_the_limit_and_shrinks_below() -> None:
    for rule in ("pid", "gradient"):
        m = Multiplier(packaged(update=rule), cost_limit=25.0)
        values = [m.update(100.0) for _ in range(30)]
        assert values[-1] > values[0] > 0
        after = [m.update(0.0) for _ in range(300)]
        assert after[-1] < values[-1]


def test_state_round_trip_continues_identically() -> None:
    a = Multiplier(packaged(), cost_limit=10.0)
    for c in (40.0, 3.0, 17.0):
        a.update(c)
    b = Multiplier(packaged(), cost_limit=10.0)
    b.load_state_dict(a.state_dict())
    assert [a.update(c) for c in (0.0, 80.0)] == [b.update(c) for c in (0.0, 80.0)]


class _Penalty:
    """The penalty wrapper's one attribute that the callback sets."""

    penalty_lambda = -1.0


def test_callback_state_is_a_copy_and_restores_lambda_and_history() -> None:
    a = LagrangianCallback(Multiplier(packaged(), cost_limit=10.0), _Penalty(), episode_steps=100)
    a.history.append({"timesteps": 64, "lambda": 0.5, "episode_cost": 12.0})
    a._cost, a._steps = 3.0, 64
    a.multiplier.update(40.0)
    state = a.state_dict()
    a.history[0]["lambda"] = 99.0  # the checkpoint must not follow the live callback
    a.history.append({})
    assert state["history"] == [{"timesteps": 64, "lambda": 0.5, "episode_cost": 12.0}]
    penalty = _Penalty()
    b = LagrangianCallback(Multiplier(packaged(), cost_limit=10.0), penalty, episode_steps=100)
    b.load_state_dict(state)
    assert (b.history, b._cost, b._steps) == (state["history"], 3.0, 64)
    assert b.history is not state["history"]
    assert penalty.penalty_lambda == b.multiplier.value == a.multiplier.value > 0.0


def test_settings_of_the_wrong_type_are_refused_naming_them() -> None:
    with pytest.raises(AgentInputError, match=r"^lr must be a real number, got '1e-3' \(str\)"):
        packaged(lr="1e-3")
    with pytest.raises(AgentInputError, match="d_delay must be an integer, got True"):
        packaged(d_delay=True)


def test_settings_come_from_the_yaml_and_are_validated(tmp_path: Path) -> None:
    entry = load_hyperparams()["penalty_pid"]
    config = make_run_config("penalty_pid", 0)
    assert config.cost_limit == DEFAULT_COST_LIMIT
    assert config.lagrangian == entry  # the packaged YAML's entry, every setting
    assert make_run_config("shielded", 0).lagrangian == {}
    with pytest.raises(AgentInputError, match="'lagrangian' is now called 'penalty_pid'"):
        make_run_config("lagrangian", 0)
    # another YAML's entry is completed from the packaged one, the only home of the defaults
    data = yaml.safe_load(Path(DEFAULT_HYPERPARAMS).read_text(encoding="utf-8"))
    data["SafeExo-v0"]["penalty_pid"] = {"kp": 0.5, "update": "gradient"}
    other = tmp_path / "ppo.yml"
    other.write_text(yaml.safe_dump(data), encoding="utf-8")
    mine = make_run_config("penalty_pid", 0, hyperparams_path=other).lagrangian
    assert mine == {**entry, "kp": 0.5, "update": "gradient"}
    with pytest.raises(AgentInputError, match=r"unknown keys \['kq'\]"):
        LagrangianSettings.from_mapping({**entry, "kq": 1})
    with pytest.raises(AgentInputError, match=r"missing keys \['d_delay', 'ema_alpha_d'"):
        LagrangianSettings.from_mapping({"kp": 0.1, "update": "pid"})
    with pytest.raises(AgentInputError, match=r"lagrangian\.update"):
        packaged(update="adam")
    with pytest.raises(AgentInputError, match="cost_limit"):
        make_run_config("penalty_pid", 0, cost_limit=-1.0)
    with pytest.raises(AgentInputError, match="cost_limit"):
        Multiplier(packaged(), cost_limit=math.nan)


@pytest.mark.parametrize("limit", [0.0, 25.0])
def test_penalty_pid_arm_trains_on_the_penalised_reward_and_reports_task_return(limit) -> None:
    config = make_run_config(
        "penalty_pid",
        0,
        timesteps=256,
        n_envs=2,
        eval_episodes=2,
        max_episode_steps=64,
        overrides=TINY,
        cost_limit=limit,
        env_kwargs={"y_max": 0.05},  # random actions violate often
    )
    result = execute_task(RunTask(config)).result
    lag = result["train"]["lagrangian"]
    history = lag["history"]
    assert [h["timesteps"] for h in history] == [128, 256]
    # J_c of a rollout: its cost per step times the episode length (64 here)
    costs = [h["cumulative_cost"] for h in result["train"]["history"]]
    per_rollout = np.diff([0.0, *costs])
    assert [h["episode_cost"] for h in history] == pytest.approx(per_rollout / 128 * 64)
    # λ follows the rule from the measured costs
    m = Multiplier(LagrangianSettings.from_mapping(config.lagrangian), cost_limit=limit)
    assert [h["lambda"] for h in history] == pytest.approx([m.update(c) for c in per_rollout / 2])
    assert lag["final_lambda"] == history[-1]["lambda"] and math.isfinite(lag["final_lambda"])
    # the evaluation is on the task reward: per step at least -4 (the env's clipped error)
    assert all(e["task_return"] >= -4.01 * e["length"] for e in result["eval"]["per_episode"])
    assert all(math.isfinite(r) for r in result["train"]["episode_returns"])
