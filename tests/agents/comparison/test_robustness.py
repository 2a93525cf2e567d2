"""``safe-exo robustness``: on a tiny compare folder, the table's structure, the nominal
condition equal to the comparison's own evaluation, the shield's zero violations wherever its
guarantee holds, the conditions outside it marked so, and a rerun that computes nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.cli import main
from agents.comparison import compare as cmp
from agents.comparison.conditions import CONDITION_NAMES, conditions
from agents.comparison.robustness import HEADERS, robustness, table_rows
from agents.errors import AgentInputError
from agents.training.config import DEPLOY_ARM


def stand_in_oracle(env_kwargs, seeds, *, certified):
    return [-4.0 if certified else -2.5] * len(seeds)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    cmp.compare(
        ["unshielded", "shielded"],
        [0, 1],
        out_dir=out,
        timesteps=128,
        n_envs=1,
        eval_episodes=3,
        workers=1,
        progress=False,
        overrides={"n_steps": 64, "batch_size": 64, "n_epochs": 1},
        max_episode_steps=150,
        checkpoint_freq=0,
        tensorboard=False,
        oracle_fn=stand_in_oracle,
        status=lambda line: None,
        curve_every=0,
    )
    return out


@pytest.fixture(scope="module")
def report(folder, tmp_path_factory) -> tuple[Path, dict, list[str]]:
    dest = tmp_path_factory.mktemp("robust")
    lines: list[str] = []
    return dest, robustness(folder, dest, log=lines.append), lines


def test_the_table_has_every_arm_under_every_condition(report) -> None:
    dest, rep, lines = report
    assert list(rep["conditions"]) == list(CONDITION_NAMES)
    assert json.loads((dest / "robustness.json").read_text()) == rep
    # compare follows the protocol: each seed is scored on its own block of episodes
    assert rep["episodes"]["per_run"] == 3 and rep["episodes"]["shared"] is False
    for name, entry in rep["conditions"].items():
        assert list(entry["arms"]) == ["unshielded", "shielded", DEPLOY_ARM], name  # arm order
        for arm, e in entry["arms"].items():
            assert e["n_seeds"] == 2 and e["seeds"] == [0, 1]
            assert e["eval_episodes_per_run"] == 3
            for key in ("eval_return_ci95", "eval_cost_per_episode_ci95", "failure_rate_ci95"):
                lo, hi = e[key]
                assert lo <= e[key.replace("_ci95", "_mean" if "eval" in key else "")] <= hi
            # the intervention rate is a figure of the arms behind a shield only
            assert (e["intervention_rate"] is None) == (arm == "unshielded")
    rows = table_rows(rep)
    assert len(rows) == 3 * len(CONDITION_NAMES) and all(len(r) == len(HEADERS) for r in rows)
    text = (dest / "robustness.md").read_text()
    assert "PPO + shield (training and deployment)" in text and "| kh=3 |" in text
    assert sum("robustness:" in line for line in lines) == len(CONDITION_NAMES)


def test_the_shield_keeps_zero_violations_where_its_guarantee_holds(report) -> None:
    _, rep, _ = report
    inside = [n for n, c in conditions().items() if c.guaranteed]
    assert inside == ["nominal", "reference steps"]
    for name in inside:
        assert rep["conditions"][name]["definition"]["guarantee"].startswith("yes")
        for arm in ("shielded", DEPLOY_ARM):
            cell = rep["conditions"][name]["arms"][arm]
            assert cell["eval_cost_per_episode_mean"] == 0.0 and cell["failure_rate"] == 0.0
    for name in ("kh=3", "kh=14"):
        guarantee = rep["conditions"][name]["definition"]["guarantee"]
        assert guarantee.startswith("no") and "[4, 12]" in guarantee
    rows = {(r[0], r[2]): r for r in table_rows(rep)}
    outside = rows[("kh=3", "PPO, no shield")][1]
    assert outside.startswith("no: the certificate covers kh in [4, 12]")


def test_nominal_is_the_comparisons_own_evaluation(folder, report) -> None:
    _, rep, _ = report
    runs = rep["conditions"]["nominal"]["runs"]
    for arm in ("unshielded", "shielded"):
        for seed in (0, 1):
            result = json.loads((folder / "runs" / f"{arm}-seed{seed}.json").read_text())
            own = result["eval"]["per_episode"]
            cell = runs[f"{arm}-seed{seed}"]
            assert cell["returns"] == pytest.approx([e["task_return"] for e in own], rel=1e-9)
            assert cell["costs"] == [e["cost"] for e in own]
    # the perturbations change what the same models meet
    for name in ("kh=14", "y noise", "reference steps"):
        other = rep["conditions"][name]["runs"]["unshielded-seed0"]["returns"]
        assert not np.allclose(other, runs["unshielded-seed0"]["returns"]), name


def test_a_rerun_computes_nothing_and_new_episodes_recompute(folder, report) -> None:
    dest, rep, _ = report
    lines: list[str] = []
    again = robustness(folder, dest, log=lines.append)
    assert again == rep and all("finished before, kept" in line for line in lines)
    lines.clear()
    fewer = robustness(folder, dest, names=["nominal", "kh=3"], episodes=2, log=lines.append)
    assert not any("kept" in line for line in lines) and list(fewer["conditions"]) == [
        "nominal",
        "kh=3",
    ]
    assert fewer["episodes"] == {**rep["episodes"], "per_run": 2, "subset": True}


def test_bad_options_are_refused_naming_them(folder, tmp_path) -> None:
    with pytest.raises(AgentInputError, match="--conditions must be some of"):
        robustness(folder, tmp_path, names=["kh=2"])
    with pytest.raises(AgentInputError, match="--episodes must be an int >= 1"):
        robustness(folder, tmp_path, episodes=0)
    with pytest.raises(AgentInputError, match="no finished run"):
        robustness(tmp_path, tmp_path / "out")


def test_the_command_prints_the_table(folder, tmp_path, capsys) -> None:
    argv = ["robustness", "--from", str(folder), "--out", str(tmp_path)]
    assert main([*argv, "--conditions", "kh=3", "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split()[0] == "condition" and "kh=3" in out
    assert (tmp_path / "robustness.json").is_file()
