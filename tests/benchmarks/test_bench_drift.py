"""The cost table's episode runner: the shield's own figures against the env's true state."""

from __future__ import annotations

import numpy as np

from benchmarks.bench_drift import COST_RATES, drift_options, shielded_episodes


def test_rate_zero_is_the_constant_plant_and_the_shield_without_the_option() -> None:
    assert COST_RATES[0] == 0.0 and drift_options(0.0) == ({}, {})
    env, shield = drift_options(4.0)
    assert env == {"kh_schedule": {"kind": "rate-limited", "rate": 4.0}}
    assert shield == {"kh_rate_bound": 4.0}


def test_a_push_against_a_drifting_stiffness_is_held_inside_and_counted() -> None:
    """Full force for a whole episode with kh(t) drifting at 4/s: the certified shield steps
    in, no step violates, B̂ + R ≥ B at every sample, and the monitor stays silent."""
    calls = []

    def push(obs: np.ndarray) -> np.ndarray:
        return np.ones((len(obs), 1), dtype=np.float32)

    row = shielded_episodes(push, lambda: calls.append(1), 4.0, [20000, 20001], {})
    assert calls == [1] and row["steps"] == 2000
    assert (row["violating"], row["breaches"], row["flags"]) == (0, 0, 0)
    assert 0.0 < row["intervention_rate"] <= row["backup_rate"] < 1.0
    assert row["return_mean"] < 0.0
