"""The multipliers of ppo_lag and cppo_pid: hand-computed steps, torch's Adam as an oracle of
OmniSafe's Lagrange, d = 0 without NaN, rising above the limit and falling back below it."""

from __future__ import annotations

import itertools
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.errors import AgentInputError
from agents.training.cost_multipliers import (
    GradientLagrange,
    GradientLagrangeSettings,
    PIDLagrange,
    PIDLagrangeSettings,
    make_multiplier,
)


def test_sgd_lagrange_hand_computed_and_projected() -> None:
    s = GradientLagrangeSettings.from_mapping(
        dict(lagrangian_multiplier_init=0.5, lambda_lr=0.1, lambda_optimizer="SGD")
    )
    m = GradientLagrange(s, cost_limit=10.0)
    assert m.update(20.0) == pytest.approx(1.5)  # 0.5 + 0.1·(20 − 10)
    assert m.update(15.0) == pytest.approx(2.0)
    assert m.update(0.0) == pytest.approx(1.0)  # falls back below the limit
    assert m.update(0.0) == pytest.approx(0.0)
    assert m.update(0.0) == 0.0  # 0 − 1 is projected to 0


#: OmniSafe's PPOLag lagrange_cfgs (the packaged entry's learning rate is tuned, see the YAML).
OMNISAFE_PPOLAG = {
    "lagrangian_multiplier_init": 0.001,
    "lambda_lr": 0.035,
    "lambda_optimizer": "Adam",
    "lagrangian_upper_bound": None,
}


def test_adam_lagrange_first_steps_hand_computed() -> None:
    m = GradientLagrange(GradientLagrangeSettings.from_mapping(OMNISAFE_PPOLAG), cost_limit=25.0)
    assert m.value == pytest.approx(0.001)
    # step 1: m̂ = g, v̂ = g², so λ moves by lr·g/(|g| + ε) ≈ lr against g = −(J − d) = −10
    assert m.update(35.0) == pytest.approx(0.001 + 0.035 * 10 / (10 + 1e-8))
    # after step 1: m = 0.1·(−10) = −1, v = 0.001·100 = 0.1; step 2, g = +5:
    # m = 0.9·(−1) + 0.1·5 = −0.4, v = 0.999·0.1 + 0.001·25 = 0.1249, m̂ = m/0.19, v̂ = v/0.001999
    m_hat, v_hat = -0.4 / 0.19, 0.1249 / (1 - 0.999**2)
    expected = 0.036 - 0.035 * m_hat / (math.sqrt(v_hat) + 1e-8)
    assert m.update(20.0) == pytest.approx(expected, rel=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    costs=st.lists(st.floats(0, 200), min_size=1, max_size=25),
    limit=st.sampled_from([0.0, 25.0]),
    upper=st.sampled_from([None, 0.5]),
)
def test_adam_lagrange_equals_omnisafes_torch_form(costs, limit, upper) -> None:
    """OmniSafe's Lagrange is a torch Parameter under torch.optim.Adam, clamped after a step."""
    s = GradientLagrangeSettings.from_mapping(dict(OMNISAFE_PPOLAG, lagrangian_upper_bound=upper))
    m = GradientLagrange(s, cost_limit=limit)
    lam = torch.nn.Parameter(torch.tensor(0.001, dtype=torch.float64))
    opt = torch.optim.Adam([lam], lr=0.035)
    for cost in costs:
        opt.zero_grad()
        (-lam * (cost - limit)).backward()
        opt.step()
        lam.data.clamp_(0.0, upper)
        assert m.update(cost) == pytest.approx(lam.item(), abs=1e-9)
        assert m.value >= 0.0


def test_pid_lagrange_hand_computed() -> None:
    m = PIDLagrange(
        PIDLagrangeSettings.from_mapping(None), cost_limit=25.0
    )  # OmniSafe's CPPOPID defaults
    assert m.value == 0.0  # OmniSafe's penalty before the first update
    # J = 35: Δ = 10; I = 0.001 + 0.1; P = 0.05·10; EMA(J) = 1.75, D = 1.75 − 0
    assert m.update(35.0) == pytest.approx(0.1 * 0.5 + 0.101 + 0.01 * 1.75)
    # J = 35: I = 0.201; P = 0.95·0.5 + 0.5; EMA(J) = 0.95·1.75 + 1.75; D = EMA − 0
    assert m.update(35.0) == pytest.approx(0.1 * 0.975 + 0.201 + 0.01 * 3.4125)


def test_pid_bound_only_without_sum_norm() -> None:
    bounded = PIDLagrange(
        PIDLagrangeSettings.from_mapping(dict(sum_norm=False, penalty_max=2.0)), cost_limit=0.0
    )
    free = PIDLagrange(PIDLagrangeSettings.from_mapping(None), cost_limit=0.0)
    for _ in range(5):
        bounded.update(1000.0)
        free.update(1000.0)
    assert bounded.value == 2.0
    assert free.value > 2.0  # OmniSafe: sum_norm leaves λ unbounded


@pytest.mark.parametrize("arm", ["ppo_lag", "cppo_pid"])
def test_lambda_rises_above_the_limit_and_falls_back_below(arm) -> None:
    m = make_multiplier(arm, None, cost_limit=25.0)
    trace = [m.update(60.0) for _ in range(15)]
    assert all(b > a for a, b in itertools.pairwise(trace))
    low = [m.update(0.0) for _ in range(40)]
    # Adam's momentum carries λ up for a few epochs after the switch; then it falls
    tail = low[10:]
    assert low[-1] < trace[-1] and all(b <= a for a, b in itertools.pairwise(tail))
    assert min(low) >= 0.0


@pytest.mark.parametrize("arm", ["ppo_lag", "cppo_pid"])
def test_zero_limit_and_zero_cost_keep_lambda_finite_and_nonnegative(arm) -> None:
    m = make_multiplier(arm, None, cost_limit=0.0)
    values = [m.update(0.0) for _ in range(20)]
    assert all(math.isfinite(v) and v >= 0.0 for v in values)
    if arm == "ppo_lag":
        assert values == [pytest.approx(0.001)] * 20  # a zero gradient: Adam does not move
    rising = [m.update(3.0) for _ in range(5)]
    assert all(b > a for a, b in itertools.pairwise(rising))


@pytest.mark.parametrize("arm", ["ppo_lag", "cppo_pid"])
def test_state_round_trip_continues_the_same_sequence(arm) -> None:
    a = make_multiplier(arm, None, cost_limit=5.0)
    for cost in (9.0, 3.0, 12.0):
        a.update(cost)
    b = make_multiplier(arm, None, cost_limit=5.0)
    b.load_state_dict(a.state_dict())
    assert [a.update(c) for c in (7.0, 0.0, 20.0)] == [b.update(c) for c in (7.0, 0.0, 20.0)]


def test_bad_settings_and_costs_are_refused() -> None:
    with pytest.raises(AgentInputError, match="diff_norm"):
        PIDLagrangeSettings.from_mapping(dict(diff_norm=True))
    with pytest.raises(AgentInputError, match="unknown keys"):
        make_multiplier("cppo_pid", {"kp": 0.1}, 0.0)
    with pytest.raises(AgentInputError, match="lambda_optimizer"):
        GradientLagrangeSettings.from_mapping(dict(lambda_optimizer="RMSprop"))
    with pytest.raises(AgentInputError, match="arm"):
        make_multiplier("lagrangian", None, 0.0)
    with pytest.raises(AgentInputError, match="cost_limit"):
        make_multiplier("ppo_lag", None, -1.0)
    with pytest.raises(AgentInputError, match=r"cppo_pid\.pid_delta_p_ema_alpha "):
        PIDLagrangeSettings.from_mapping(dict(pid_delta_p_ema_alpha=1.0))
    with pytest.raises(AgentInputError, match=r"cppo_pid\.pid_d_delay "):
        PIDLagrangeSettings.from_mapping(dict(pid_d_delay=0))
    for arm in ("ppo_lag", "cppo_pid"):
        m = make_multiplier(arm, None, 0.0)
        for bad in (float("nan"), -1.0, float("inf")):
            with pytest.raises(AgentInputError, match="episode_cost"):
                m.update(bad)


@pytest.mark.parametrize(
    ("entry", "settings", "expected"),
    [
        ({"lambda_lr": "0.035"}, GradientLagrangeSettings, "lambda_lr must be a real number"),
        ({"lagrangian_upper_bound": "none"}, GradientLagrangeSettings, "a real number or None"),
        ({"pid_kp": None}, PIDLagrangeSettings, "pid_kp must be a real number, got None"),
        ({"pid_d_delay": 10.0}, PIDLagrangeSettings, "pid_d_delay must be an integer"),
        ({"sum_norm": "yes"}, PIDLagrangeSettings, "sum_norm must be True or False"),
    ],
)
def test_a_yaml_value_of_the_wrong_type_is_refused_naming_it(entry, settings, expected) -> None:
    # e.g. YAML reads 1e-3 (no dot) as a string
    with pytest.raises(AgentInputError, match=expected):
        settings.from_mapping(entry)


@pytest.mark.parametrize("arm", ["ppo_lag", "cppo_pid"])
def test_a_runs_multiplier_settings_are_the_yamls_entry_of_its_arm(arm, tmp_path) -> None:
    import yaml

    from agents.training.config import DEFAULT_HYPERPARAMS, load_hyperparams, make_run_config

    config = make_run_config(arm, 0)
    assert config.lagrangian == load_hyperparams()[arm]  # every setting, written in the YAML
    assert config.cost_limit == 0.0  # the default d
    assert make_run_config(arm, 0, cost_limit=25.0).cost_limit == 25.0
    assert make_run_config("shielded", 0).cost_limit is None
    data = yaml.safe_load(DEFAULT_HYPERPARAMS.read_text(encoding="utf-8"))
    key = "lambda_lr" if arm == "ppo_lag" else "pid_kp"
    data["SafeExo-v0"][arm] = {key: 0.5}
    other = tmp_path / "ppo.yml"
    other.write_text(yaml.safe_dump(data), encoding="utf-8")
    assert make_run_config(arm, 0, hyperparams_path=other).lagrangian == {
        **load_hyperparams()[arm],
        key: 0.5,
    }
    data["SafeExo-v0"][arm] = {"kp": 0.5}
    other.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(AgentInputError, match=rf"{arm}: unknown keys \['kp'\]"):
        make_run_config(arm, 0, hyperparams_path=other)
