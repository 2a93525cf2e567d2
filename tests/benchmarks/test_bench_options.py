"""The options table: per option, the mean over its seeds against the certified optimum; runs
kept in a folder are reused while their config is unchanged."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.errors import AgentInputError
from agents.verification.targets import BACKUP_BAND_RATE
from benchmarks import bench_options


def _fake_run(returns: dict, calls: list):
    def fake(option: str, seed: int, timesteps: int | None, *args: object) -> dict:
        calls.append((option, seed))
        return {
            "option": option,
            "seed": seed,
            "eval_seeds": [10_000, 10_001],
            "return_mean": returns[option, seed],
            "violating_steps_total": 0,
            "cost_mean": 0.0,
            "intervention_rate": 0.01 * (seed - 999),
            "train_cost_total": 0.0,
        }

    return fake


def test_the_table_averages_each_options_seeds_against_the_optimum(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    returns = {(o, s): -6.0 - (s - 1000) for o in bench_options.OPTIONS for s in (1000, 1001)}
    returns |= {("band", 1000): -5.5, ("band", 1001): -6.5}
    calls: list = []
    import agents.comparison.clairvoyant

    monkeypatch.setattr(bench_options, "_run", _fake_run(returns, calls))
    monkeypatch.setattr(
        agents.comparison.clairvoyant,
        "clairvoyant_returns",
        lambda env, seeds, certified: [-4.0, -6.0],
    )
    result = bench_options.run(seeds=2, workers=0)
    assert result["clairvoyant_certified_return_mean"] == -5.0
    band = result["options"]["band"]
    assert band["return_mean"] == -6.0 and band["loss_ratio"] == pytest.approx(1.2)
    assert band["intervention_rate"] == pytest.approx(0.015) and band["seeds"] == [1000, 1001]
    assert band["arm"] == "shielded" and band["shield_kwargs"] == {
        "backup_band_rate": BACKUP_BAND_RATE
    }
    assert result["options"]["history"]["env_kwargs"] == {"history": 4}
    md = bench_options.markdown(result)
    assert md.count("\n") == 1 + len(bench_options.OPTIONS) and "| 1.20 |" in md
    assert sorted(calls) == sorted(returns)


def test_reported_seeds_are_refused_before_any_training(monkeypatch: pytest.MonkeyPatch) -> None:
    from agents.comparison.protocol import ProtocolError

    monkeypatch.setattr(bench_options, "_run", lambda *a: pytest.fail("trained"))
    with pytest.raises(ProtocolError, match="reported evaluation episode"):
        bench_options.run(options=["band"], workers=0, eval_seed_base=10_050)


def test_unknown_options_are_refused_before_any_training() -> None:
    with pytest.raises(AgentInputError, match="bnad"):
        bench_options.run(options=["bnad"], workers=0)


def test_every_option_is_a_valid_run_config() -> None:
    for name in bench_options.OPTIONS:
        config = bench_options._config(bench_options.OPTIONS[name], 1000, 2048)
        assert config.arm == bench_options.OPTIONS[name].arm


def test_an_unshielded_row_is_deployed_under_the_shielded_arms_settings() -> None:
    from agents.training.config import make_run_config, shielded_arm_shield_kwargs

    config = bench_options._config(bench_options.OPTIONS["unshielded"], 1000, 2048)
    assert dict(config.shield_kwargs) == shielded_arm_shield_kwargs() != {}
    assert config.shield_kwargs == make_run_config("unshielded", 1000).shield_kwargs
    slab = bench_options._config(bench_options.OPTIONS["slab"], 1000, 2048)
    assert dict(slab.shield_kwargs) == {}  # a shielded row keeps its own: the defaults here


def test_a_kept_run_is_reused_and_a_changed_one_is_not(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import agents.training.train

    trained: list = []

    class Output:
        def __init__(self, config) -> None:
            trained.append(config.timesteps)
            ev = {
                "return_mean": -7.0,
                "violating_steps_total": 0,
                "cost_mean": 0.0,
                "intervention_rate": 0.1,
            }
            self.result = {"eval": ev, "train": {"cost_total": 0.0}}

    monkeypatch.setattr(agents.training.train, "execute_task", lambda task: Output(task.config))
    first = bench_options._run("band", 1000, 2048, str(tmp_path))
    again = bench_options._run("band", 1000, 2048, str(tmp_path))
    assert first == again and trained == [2048]
    bench_options._run("band", 1000, 4096, str(tmp_path))  # another config: trained anew
    assert trained == [2048, 4096]
