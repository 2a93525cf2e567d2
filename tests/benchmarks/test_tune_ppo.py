"""The tuning candidates: the unshielded arm only, on episodes no comparison reports."""

from __future__ import annotations

import pytest

from agents.training.config import EVAL_SEED_BASE
from benchmarks import bench_options, tune_ppo


def test_candidates_tune_the_unshielded_arm_on_their_own_episodes() -> None:
    compare_seeds = set(range(EVAL_SEED_BASE, EVAL_SEED_BASE + 1000))
    for name, option in tune_ppo.CANDIDATES.items():
        assert option.arm == "unshielded", name
        config = bench_options._config(option, 0, None, tune_ppo.TUNING_SEED_BASE)
        assert not compare_seeds & set(config.eval_seeds), name
        assert 0.9 <= config.hyperparams["gamma"] <= 0.99, name


def test_the_base_candidate_is_fixed_whatever_the_yaml_holds() -> None:
    config = bench_options._config(tune_ppo.CANDIDATES["yaml"], 0, None)
    assert config.hyperparams["gamma"] == pytest.approx(0.99)
    assert config.timesteps == tune_ppo.BASE_STEPS


@pytest.fixture
def seen(monkeypatch) -> dict:
    """The keywords ``bench_options.run`` gets from the command line (nothing is trained)."""
    calls: dict = {}

    def fake_run(**kwargs):
        calls.update(kwargs)
        return {"options": {}, "clairvoyant_certified_return_mean": -1.0, "eval_seeds": []}

    monkeypatch.setattr(bench_options, "run", fake_run)
    return calls


def test_the_command_line_chooses_among_the_candidates(seen, capsys) -> None:
    tune_ppo.main(["--options", "gamma_0.98,yaml", "--seeds", "3", "--workers", "0"])
    assert seen["options"] == ["gamma_0.98", "yaml"] and seen["seeds"] == 3
    assert seen["table"] is tune_ppo.CANDIDATES
    assert seen["eval_seed_base"] == tune_ppo.TUNING_SEED_BASE
    assert capsys.readouterr().out.startswith("| arm | option |")


def test_the_tuning_episodes_can_be_chosen_on_the_command_line(seen, capsys) -> None:
    bench_options.main(["--options", "band"])
    assert seen["eval_seed_base"] is None  # compare's evaluation episodes
    bench_options.main(["--options", "band", "--eval-seed-base", "20000"])
    assert seen["eval_seed_base"] == 20000
    with pytest.raises(SystemExit):
        bench_options.main(["--eval-seed-base", "-1"])
    assert "--eval-seed-base must be >= 0, got -1" in capsys.readouterr().err
