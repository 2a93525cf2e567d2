"""The tuning candidates: the unshielded arm only, on episodes no comparison reports."""

from __future__ import annotations

import pytest

from agents.training.config import EVAL_SEED_BASE
from benchmarks import bench_options, tune_ppo


def test_candidates_tune_the_unshielded_arm_on_their_own_episodes() -> None:
    compare_seeds = set(range(EVAL_SEED_BASE, EVAL_SEED_BASE + 1000))  # 10 seeds x 100
    for name, option in tune_ppo.CANDIDATES.items():
        assert option.arm == "unshielded", name
        config = bench_options._config(option, 1000, None, tune_ppo.TUNING_SEED_BASE)
        assert not compare_seeds & set(config.eval_seeds), name
        # no training env of a tuning run is one of a reported run (seeds 0..9, 16 envs each)
        assert config.seed >= 10 + 16 and config.eval_seeds[0] == 20_000, name
        assert 0.9 <= config.hyperparams["gamma"] <= 0.99, name


@pytest.mark.parametrize(
    ("seed", "episode", "fragment"),
    [
        (0, 20_000, "tuning training seed 0 reaches the reported runs"),
        (9, 20_000, "tuning training seed 9 reaches the reported runs"),
        (1000, 10_000, "tuning evaluation episode 10000 is a reported evaluation episode"),
        (1000, 10_995, "tuning evaluation episode 10995 is a reported"),
    ],
)
def test_a_tuning_run_cannot_reach_a_reported_seed_or_episode(seed, episode, fragment) -> None:
    from agents.comparison.protocol import ProtocolError

    option = tune_ppo.CANDIDATES["yaml"]
    with pytest.raises(ProtocolError, match=fragment):
        bench_options._config(option, seed, None, episode)


def test_the_command_refuses_reported_episodes_before_any_training(capsys) -> None:
    with pytest.raises(SystemExit):
        tune_ppo.main(["--options", "yaml", "--eval-seed-base", "10000", "--workers", "0"])
    assert "is a reported evaluation episode" in capsys.readouterr().err
    assert bench_options.tuning_seeds(3) == [1000, 1001, 1002]


def test_the_base_candidate_is_fixed_whatever_the_yaml_holds() -> None:
    config = bench_options._config(tune_ppo.CANDIDATES["yaml"], 1000, None)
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
    assert seen["eval_seed_base"] is None  # the protocol's tuning episodes
    assert seen["eval_episodes"] == bench_options.TUNING_EPISODES
    bench_options.main(["--options", "band", "--eval-seed-base", "20050"])
    assert seen["eval_seed_base"] == 20050
    with pytest.raises(SystemExit):
        bench_options.main(["--eval-seed-base", "-1"])
    assert "--eval-seed-base must be >= 0, got -1" in capsys.readouterr().err
