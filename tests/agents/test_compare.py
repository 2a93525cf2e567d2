"""``safe-exo compare``: result files and schema, totals over seeds, resume, failures, CLI."""

from __future__ import annotations

import argparse
import csv
import functools
import json
import shutil
from pathlib import Path

import pytest

from agents import compare as cmp
from agents.config import DEPLOY_ARM
from agents.errors import AgentInputError, CompareError
from agents.train import execute_task
from shields.fileio import TEMP_PREFIX

TINY = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}
OPTIONS = {
    "timesteps": 128,
    "n_envs": 1,
    "eval_episodes": 2,
    "workers": 1,
    "progress": False,
    "overrides": TINY,
    "max_episode_steps": 64,
    "checkpoint_freq": 64,
}
ARMS = ["unshielded", "shielded", "penalty"]
REPORTED = [*ARMS, DEPLOY_ARM]


def _never(task, queue):
    raise AssertionError(f"run function called for {task.config.name}, which was finished")


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("compare")
    summary = cmp.compare(ARMS, [0, 1], out_dir=out, **OPTIONS)
    return out, summary


@pytest.fixture
def copy_of(finished, tmp_path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(finished[0], out)
    return out


def _runs(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))}


def _mtimes(out: Path) -> dict[str, int]:
    return {str(p): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}


def test_compare_writes_every_result_file(finished) -> None:
    out, _ = finished
    names = {f"{arm}-seed{s}" for arm in ARMS for s in (0, 1)}
    assert set(_runs(out)) == names
    assert {p.stem for p in (out / "models").glob("*.zip")} == names
    for name in names:
        checkpoints = sorted(p.name for p in (out / "checkpoints" / name).iterdir())
        assert checkpoints == ["model_128_steps.zip", "model_64_steps.zip"]
    for fname in ("summary.json", "summary.csv", "summary.md", "runs.csv"):
        assert (out / fname).stat().st_size > 0
    for fname in ("train_violations.png", "train_return.png", "eval_bars.png"):
        assert (out / "plots" / fname).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.rglob(TEMP_PREFIX + "*")]  # no temporary file left behind


def test_summary_schema_and_totals_are_sums_over_seeds(finished) -> None:
    out, summary = finished
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    arms = summary["arms"]
    assert list(arms) == REPORTED
    runs = _runs(out)
    for arm in REPORTED:
        entry = arms[arm]
        source = "unshielded" if arm == DEPLOY_ARM else arm
        ev_key = "eval_deployed_shielded" if arm == DEPLOY_ARM else "eval"
        mine = [runs[f"{source}-seed{s}"] for s in (0, 1)]
        assert entry["seeds"] == [0, 1] and entry["n_runs"] == 2
        assert entry["trained_as"] == source
        assert entry["evaluated_with_shield"] == (arm in ("shielded", DEPLOY_ARM))
        assert entry["train_cost_total"] == pytest.approx(
            sum(r["train"]["cost_total"] for r in mine)
        )
        assert entry["train_timesteps_total"] == 2 * 128
        assert entry["train_interventions_total"] == sum(
            r["train"]["interventions_total"] for r in mine
        )
        assert entry["eval_cost_total"] == pytest.approx(sum(r[ev_key]["cost_total"] for r in mine))
        assert entry["eval_episodes_total"] == 4
        returns = [r[ev_key]["return_mean"] for r in mine]
        assert entry["per_seed"]["eval_return_mean"] == pytest.approx(returns)
        assert entry["mean"]["eval_return_mean"] == pytest.approx(sum(returns) / 2)
        assert entry["std"]["eval_return_mean"] == pytest.approx(
            abs(returns[0] - returns[1]) / 2**0.5
        )
        for key in ("train_cost_total", "eval_cost_total", "eval_violating_steps_total"):
            assert isinstance(entry[key], (int, float))
    # the deployment entry is the unshielded training, evaluated under the shield
    assert arms[DEPLOY_ARM]["train_cost_total"] == arms["unshielded"]["train_cost_total"]
    assert arms["unshielded"]["mean"]["eval_intervention_rate"] == 0.0


def test_csv_and_markdown_match_the_runs(finished) -> None:
    out, summary = finished
    runs = _runs(out)
    with open(out / "runs.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert sorted((r["arm"], r["seed"]) for r in rows) == sorted(
        (arm, str(s)) for arm in REPORTED for s in (0, 1)
    )
    for row in rows:
        source = "unshielded" if row["arm"] == DEPLOY_ARM else row["arm"]
        ev = runs[f"{source}-seed{row['seed']}"]
        ev = ev["eval_deployed_shielded"] if row["arm"] == DEPLOY_ARM else ev["eval"]
        assert float(row["eval_return_mean"]) == pytest.approx(ev["return_mean"])
    with open(out / "summary.csv", newline="") as handle:
        srows = {r["arm"]: r for r in csv.DictReader(handle)}
    assert (
        float(srows["penalty"]["eval_cost_total"]) == summary["arms"]["penalty"]["eval_cost_total"]
    )
    md = (out / "summary.md").read_text().splitlines()
    table = [line for line in md if line.startswith("| ")]
    assert len(table) == 2 + len(REPORTED)
    assert [line.split(" | ")[0].lstrip("| ") for line in table[2:]] == REPORTED


def test_rerun_redoes_nothing(finished, copy_of: Path) -> None:
    before = {k: v for k, v in _mtimes(copy_of).items() if "/runs/" in k or "/models/" in k}
    summary = cmp.compare(ARMS, [0, 1], out_dir=copy_of, run_fn=_never, **OPTIONS)
    after = _mtimes(copy_of)
    assert before and all(after[k] == v for k, v in before.items())
    assert summary["arms"] == finished[1]["arms"]


def test_interrupted_compare_resumes_only_the_missing_run(copy_of: Path) -> None:
    (copy_of / "runs" / "penalty-seed1.json").unlink()
    kept = {k: v for k, v in _mtimes(copy_of).items() if "/runs/" in k}
    calls: list[str] = []

    def counting(task, queue):
        calls.append(task.config.name)
        return execute_task(task, queue)

    cmp.compare(ARMS, [0, 1], out_dir=copy_of, run_fn=counting, **OPTIONS)
    assert calls == ["penalty-seed1"]
    after = _mtimes(copy_of)
    assert all(after[k] == v for k, v in kept.items())
    assert (copy_of / "runs" / "penalty-seed1.json").exists()


def test_changed_config_reruns_and_failures_keep_finished_runs(copy_of: Path) -> None:
    old = (copy_of / "runs" / "shielded-seed0.json").read_bytes()
    with pytest.raises(CompareError, match="6 run") as err:
        cmp.compare(ARMS, [0, 1], out_dir=copy_of, run_fn=_never, **{**OPTIONS, "eval_episodes": 3})
    assert "shielded-seed0" in str(err.value)
    assert (copy_of / "runs" / "shielded-seed0.json").read_bytes() == old
    # one run fails, the other still runs and is saved
    for name in ("penalty-seed0", "penalty-seed1"):
        (copy_of / "runs" / f"{name}.json").unlink()

    def flaky(task, queue):
        if task.config.seed == 0:
            raise RuntimeError("worker lost")
        return execute_task(task, queue)

    with pytest.raises(CompareError, match="penalty-seed0: RuntimeError: worker lost"):
        cmp.compare(ARMS, [0, 1], out_dir=copy_of, run_fn=flaky, **OPTIONS)
    assert (copy_of / "runs" / "penalty-seed1.json").exists()
    assert not (copy_of / "runs" / "penalty-seed0.json").exists()


def test_penalty_totals_with_violations(tmp_path: Path) -> None:
    # a tight force limit makes the first policies violate, so totals are non-trivial sums
    summary = cmp.compare(
        ["penalty"], [0, 1], out_dir=tmp_path, env_kwargs={"y_max": 0.05}, **OPTIONS
    )
    entry = summary["arms"]["penalty"]
    runs = _runs(tmp_path)
    train = [runs[f"penalty-seed{s}"]["train"]["cost_total"] for s in (0, 1)]
    assert min(train) > 0
    assert entry["train_cost_total"] == pytest.approx(sum(train))
    steps = [runs[f"penalty-seed{s}"]["train"]["violating_steps_total"] for s in (0, 1)]
    assert entry["train_violating_steps_total"] == sum(steps)
    assert entry["per_seed"]["train_violating_steps"] == steps
    assert list(summary["arms"]) == ["penalty"]  # no deployment entry without unshielded


def test_cli_handler_prints_table_and_resumes(finished, copy_of: Path, capsys, monkeypatch) -> None:
    # the CLI has no option for the tiny PPO settings: bind them, and forbid any training
    real = cmp.compare
    monkeypatch.setattr(
        cmp, "compare", functools.partial(real, overrides=TINY, max_episode_steps=64, run_fn=_never)
    )
    parser = argparse.ArgumentParser()
    cmp.add_compare_parser(parser.add_subparsers())
    argv = ["compare", "--out", str(copy_of), "--seeds", "2", "--timesteps", "128"]
    argv += ["--n-envs", "1", "--eval-episodes", "2", "--workers", "1", "--no-progress"]
    args = parser.parse_args(argv)
    assert args.arms == "unshielded,shielded,penalty" and args.backend == "local"
    assert args.penalty_lambda == 10.0
    assert args.handler(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:2] == ["arm", "seeds"]
    assert [line.split()[0] for line in lines[2:-1]] == REPORTED
    assert all("±" in line for line in lines[2:-1])
    assert lines[-1].startswith("results: ")
    # a changed option makes the runs stale; the handler reports the failure with exit code 1
    args = parser.parse_args([*argv, "--penalty-lambda", "3"])
    assert args.handler(args) == 1
    assert "penalty-seed0" in capsys.readouterr().err


def test_parse_seeds_and_arms() -> None:
    assert cmp.parse_seeds("3") == [0, 1, 2]
    assert cmp.parse_seeds("0,4,7") == [0, 4, 7]
    assert cmp.parse_seeds("7,") == [7]
    assert cmp.parse_seeds(2) == [0, 1]
    for bad in ("0", "a", "1,1", "-1,2"):
        with pytest.raises(AgentInputError, match="--seeds"):
            cmp.parse_seeds(bad)
    assert cmp.parse_arms("shielded, penalty") == ["shielded", "penalty"]
    with pytest.raises(AgentInputError, match="--arms must be distinct names"):
        cmp.parse_arms("shielded,oops")
