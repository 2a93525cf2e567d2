"""The multiplier candidates: the two cost-critic arms, OmniSafe's defaults among them, on
tuning runs only, and the rule that picks one."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.training.config import packaged_entry
from benchmarks import bench_options, tune_lagrangian


def test_each_arm_has_three_candidates_on_tuning_runs_with_omnisafes_defaults_among_them() -> None:
    by_arm: dict[str, list[dict]] = {}
    for name, option in tune_lagrangian.CANDIDATES.items():
        config = bench_options._config(option, 1000, None)
        assert config.eval_seeds[0] == bench_options.PROTOCOL.tuning_episode_start, name
        assert config.cost_limit == 0.0, name
        by_arm.setdefault(config.arm, []).append(config.lagrangian)
    assert sorted(by_arm) == ["cppo_pid", "ppo_lag"]
    for arm, settings in by_arm.items():
        assert len(settings) == 3, arm
        # one candidate is the packaged entry itself (OmniSafe's defaults, as the YAML says)
        packaged = {**settings[0], **packaged_entry(arm)}
        assert packaged in settings, arm


def test_the_rule_takes_the_lowest_cost_when_none_meets_the_limit() -> None:
    rows = {
        "a": {"eval_cost_mean": 3.0, "return_mean": -5.0},
        "b": {"eval_cost_mean": 1.0, "return_mean": -9.0},
        "c": {"eval_cost_mean": 2.0, "return_mean": -4.0},
    }
    assert tune_lagrangian.choose(rows) == "b"


def test_the_rule_takes_the_best_return_among_those_that_meet_the_limit() -> None:
    rows = {
        "a": {"eval_cost_mean": 0.0, "return_mean": -7.0},
        "b": {"eval_cost_mean": 0.0, "return_mean": -6.0},
        "c": {"eval_cost_mean": 2.0, "return_mean": -4.0},
    }
    assert tune_lagrangian.choose(rows) == "b"
    assert tune_lagrangian.choose(rows, cost_limit=25.0) == "c"


@given(
    st.dictionaries(
        st.text(min_size=1, max_size=3),
        st.tuples(st.floats(0, 50), st.floats(-100, 0)),
        min_size=1,
        max_size=6,
    ),
    st.floats(0, 30),
)
def test_the_choice_is_never_beaten_on_the_rule(table, limit) -> None:
    rows = {k: {"eval_cost_mean": c, "return_mean": r} for k, (c, r) in table.items()}
    pick = rows[tune_lagrangian.choose(rows, cost_limit=limit)]
    for row in rows.values():
        if pick["eval_cost_mean"] <= limit:  # a feasible pick: no feasible row returns more
            assert row["eval_cost_mean"] > limit or row["return_mean"] <= pick["return_mean"]
        else:  # nothing is feasible: no row costs less
            assert row["eval_cost_mean"] >= pick["eval_cost_mean"]


def test_rows_without_their_cost_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"\['x'\] have no eval_cost_mean"):
        tune_lagrangian.choose({"x": {"return_mean": -1.0}})
    with pytest.raises(ValueError, match="at least one candidate"):
        tune_lagrangian.choose({})
