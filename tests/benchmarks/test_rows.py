"""The table rows: each adapter turns its module's result into ratio rows."""

from __future__ import annotations

import pytest

from benchmarks import rows


def test_adapters_turn_other_modules_results_into_ratio_rows() -> None:
    training = {
        "shielded_steps_per_s": 900.0,
        "unshielded_steps_per_s": 1000.0,
        "ratio_goal": 0.95,
        "meets_goal": False,
    }
    [row] = rows.training_rows(training)
    assert row["ratio"] == pytest.approx(0.9)
    assert (row["goal"], row["meets_goal"]) == ("≥ 0.95×", False)  # the module's own verdict
    synthesis = {
        "warmup_s": 1.0,
        "paper": {"median_s": 0.5, "vertices": 2},
        "third_order": {"median_s": 2.0, "vertices": 16},
    }
    [row] = rows.synthesis_rows(synthesis)
    assert (row["a"], row["b"], row["ratio"]) == (2.0, 0.5, 4.0)
    norms = {
        "rows": [
            {
                "case": "c",
                "batch": 10,
                "us_per_call_into": 20.0,
                "oracle_evals_per_s": 1000.0,
                "max_rel_err_vs_oracle": 1e-12,
            }
        ]
    }
    [row] = rows.norm_rows(norms)
    # oracle 1000 µs per evaluation vs 2 µs per evaluation in a batch of 10
    assert (row["a"], row["b"], row["ratio"]) == (1000.0, 2.0, 500.0)
    env = {
        "safeexo_us": 4.0,
        "safeexo_with_resets_us": 5.0,
        "pendulum_us": 8.0,
        "safeexo_reset_us": 500.0,
        "vector": {64: {"us_per_env_step": 0.25}},
        "claims": {"step_no_dearer_than_pendulum": True, "vector64_at_least_10x": True},
    }
    step_row, vec_row = rows.env_rows(env)
    assert step_row["ratio"] == pytest.approx(0.5) and step_row["meets_goal"] is True
    # the vector figure includes autoresets, so it is compared with the single env's (5 µs)
    assert vec_row["ratio"] == pytest.approx(20.0) and vec_row["goal"] == "≥ 10×"
    # Unknown shapes: rows in the table's format are taken as given, else ratio-like numbers.
    given_rows = {"rows": [{"what": "x", "a": 3.0, "b": 1.5, "unit": "µs"}]}
    assert rows.generic_rows("env", given_rows)[0]["ratio"] == pytest.approx(2.0)
    nested = {"timing": {"env_over_pendulum_ratio": 0.25, "pendulum_us": 4.0}, "ok": True}
    [row] = rows.generic_rows("env", nested)
    assert row["what"] == "timing.env_over_pendulum_ratio" and row["ratio"] == 0.25
