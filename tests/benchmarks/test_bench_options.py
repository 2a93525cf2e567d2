"""The options table: per option, the mean over its seeds against the certified optimum."""

from __future__ import annotations

import pytest

from benchmarks import bench_options


def test_the_table_averages_each_options_seeds_against_the_optimum(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    returns = {("paper_eps0", 0): -10.0, ("paper_eps0", 1): -12.0}
    returns |= {("default", 0): -6.0, ("default", 1): -7.0, ("band", 0): -5.5, ("band", 1): -6.5}

    def fake_run(option: str, seed: int, timesteps: int | None) -> dict:
        return {
            "option": option,
            "seed": seed,
            "eval_seeds": [10_000, 10_001],
            "return_mean": returns[option, seed],
            "violating_steps_total": 0,
            "intervention_rate": 0.01 * (seed + 1),
            "train_cost_total": 0.0,
        }

    import agents.clairvoyant

    monkeypatch.setattr(bench_options, "_run", fake_run)
    monkeypatch.setattr(
        agents.clairvoyant, "clairvoyant_returns", lambda env, seeds, certified: [-4.0, -6.0]
    )
    result = bench_options.run(seeds=2, workers=0)
    assert result["clairvoyant_certified_return_mean"] == -5.0
    band = result["options"]["band"]
    assert band["return_mean"] == -6.0 and band["loss_ratio"] == pytest.approx(1.2)
    assert band["intervention_rate"] == pytest.approx(0.015) and band["seeds"] == [0, 1]
    md = bench_options.markdown(result)
    assert md.count("\n") == 1 + len(bench_options.OPTIONS) and "| 1.20 |" in md
