"""``safe-exo compare``: result files and schema, totals and statistics over seeds, the
results folder that is never lost (settings, --force, arms that add up), resume, failures,
status lines, CLI.

The clairvoyant optimum (``agents.comparison.clairvoyant``) is replaced by a stand-in returning
fixed
numbers, so the loss ratios are checked against hand-computed values."""

from __future__ import annotations

import argparse
import csv
import functools
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from agents.comparison import compare as cmp
from agents.errors import AgentInputError, CompareError
from agents.training.arms import ARM_LABELS
from agents.training.config import DEPLOY_ARM
from agents.training.train import execute_task
from shields.fileio import TEMP_PREFIX

ORACLE = {False: -2.5, True: -4.0}  # the stand-in's return per episode (certified: True)


def stand_in_oracle(env_kwargs, seeds, *, certified):
    assert env_kwargs.get("max_episode_steps") == 64
    return [ORACLE[certified]] * len(seeds)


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
    "oracle_fn": stand_in_oracle,
}
ARMS = ["unshielded", "shielded", "ppo_lag", "penalty"]
REPORTED = [*ARMS, DEPLOY_ARM]
#: The rows of the headline table: the arms, then the anchors.
ROWS = [*REPORTED, "pi_shielded", "clairvoyant_certified"]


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
        assert checkpoints == ["model_64_steps.zip", "resume-64.pkl"]
    for fname in ("summary.json", "summary.csv", "summary.md", "runs.csv", "settings.json"):
        assert (out / fname).stat().st_size > 0
    plots = (
        "eval_curves.png",
        "final_performance.png",
        "train_violations.png",
        "eval_bars.png",
    )
    for fname in plots:
        assert (out / "plots" / fname).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.rglob(TEMP_PREFIX + "*")]  # no temporary file left behind


def t_interval(values: list[float]) -> list[float]:
    """Student's t 95% interval of the mean, from scipy directly."""
    mean, sem = np.mean(values), np.std(values, ddof=1) / np.sqrt(len(values))
    return list(scipy.stats.t.interval(0.95, len(values) - 1, loc=mean, scale=sem))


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
        assert entry["seeds"] == [0, 1] and entry["n_runs"] == entry["n_seeds"] == 2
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
        # the headline figures: mean and Student's t interval over the seeds' means (1 df)
        assert entry["eval_return_mean"] == pytest.approx(sum(returns) / 2)
        assert entry["eval_return_ci95"] == pytest.approx(t_interval(returns))
        assert entry["eval_return_iqm"] == pytest.approx(sum(returns) / 2)
        costs = [r[ev_key]["cost_mean"] for r in mine]
        assert entry["eval_cost_per_episode_mean"] == pytest.approx(sum(costs) / 2)
        if len(set(costs)) > 1:
            assert entry["eval_cost_per_episode_ci95"] == pytest.approx(t_interval(costs))
        else:  # no spread: the interval is the point
            assert entry["eval_cost_per_episode_ci95"] == pytest.approx([costs[0]] * 2)
        assert entry["eval_episodes_per_run"] == 2
        failed = [e["cost"] > 0 for r in mine for e in r[ev_key]["per_episode"]]
        assert entry["failure_rate"] == pytest.approx(sum(failed) / 4)
        lo, hi = entry["failure_rate_ci95"]
        assert 0.0 <= lo <= entry["failure_rate"] <= hi <= 1.0
        # tracking loss over the certified optimum's (stand-in: -4.0 per episode)
        assert entry["loss_ratio"] == pytest.approx(entry["eval_return_mean"] / -4.0)
        lo, hi = entry["loss_ratio_ci95"]
        # the reference is constant; two losses make a ratio ≥ 0, so the end is clipped at 0
        assert lo == pytest.approx(max(t_interval(returns)[1] / -4.0, 0.0))
        assert hi == pytest.approx(t_interval(returns)[0] / -4.0)
    # each seed is evaluated on its own block of the protocol's episodes
    assert summary["eval_seeds"] == [10_000, 10_001, 10_002, 10_003]
    assert runs["shielded-seed1"]["eval"]["seeds"] == [10_002, 10_003]
    protocol = summary["protocol"]
    assert protocol["reported_train_seeds"] == [0, 1]
    assert protocol["reported_eval_episodes"]["by_seed"] == {
        "0": [10_000, 10_001],
        "1": [10_002, 10_003],
    }
    assert protocol["tuning"]["train_seeds"] == [1000, 1001, 1002, 1003, 1004]
    # pairwise: the same seeds and episodes, cell by cell
    pair = summary["pairwise"]["shielded vs ppo_lag"]
    assert pair["seeds"] == [0, 1]
    diffs = [
        runs[f"shielded-seed{s}"]["eval"]["return_mean"]
        - runs[f"ppo_lag-seed{s}"]["eval"]["return_mean"]
        for s in (0, 1)
    ]
    assert len(set(diffs)) == 2  # two learners: the interval has a spread
    assert pair["eval_return"]["mean"] == pytest.approx(sum(diffs) / 2)
    assert pair["eval_return"]["ci95"] == pytest.approx(t_interval(diffs))
    assert pair["eval_return"]["probability_of_improvement"] in (0.0, 0.25, 0.5, 0.75, 1.0)
    assert set(summary["pairwise"]) == {
        *(f"shielded vs {a}" for a in ROWS if a not in ("shielded", "clairvoyant_certified")),
        f"{DEPLOY_ARM} vs unshielded",
    }
    # the anchors: the PI under the shielded arm's shield on the same episodes, and the bound
    pi = summary["anchors"]["pi_shielded"]
    assert pi["n_seeds"] == 2 and pi["eval_episodes_per_run"] == 2
    assert pi["eval_cost_per_episode_mean"] == 0.0
    assert summary["anchors"]["clairvoyant_certified"]["eval_return_mean"] == -4.0
    assert "upper bound" in summary["anchors"]["clairvoyant_certified"]["note"]
    assert summary["oracles"]["clairvoyant"]["eval_return_mean"] == -2.5
    assert summary["oracles"]["clairvoyant_certified"]["eval_return_mean"] == -4.0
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
    assert srows["shielded"]["label"] == ARM_LABELS["shielded"]
    assert float(srows["pi_shielded"]["eval_return_mean"]) == pytest.approx(
        summary["anchors"]["pi_shielded"]["eval_return_mean"]
    )
    md = (out / "summary.md").read_text()
    headline = md.split("## Pairwise")[0].splitlines()
    table = [line for line in headline if line.startswith("| ")]
    assert len(table) == 2 + len(ROWS)
    assert table[0].startswith(
        "| arm | seeds | episodes/run | return [95% CI] | cost/episode [95% CI] | "
        "failure rate [95% CI] | loss ratio [95% CI]"
    )
    cells = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in table[2:]}
    assert list(cells) == [ARM_LABELS[a] for a in ROWS]  # readable names, anchors last
    for arm in REPORTED:
        e = summary["arms"][arm]
        lo, hi = e["eval_return_ci95"]
        row = cells[ARM_LABELS[arm]]
        assert row[3] == f"{e['eval_return_mean']:.2f} [{lo:.2f}, {hi:.2f}]"
        lo, hi = e["loss_ratio_ci95"]
        assert row[6] == f"{e['loss_ratio']:.2f} [{lo:.2f}, {hi:.2f}]"
    assert cells[ARM_LABELS["clairvoyant_certified"]][3] == "-4.00 (upper bound)"
    assert "clairvoyant_certified: -4.00" in md
    assert "no causal policy reaches" in md and "best a certified-safe" not in md
    pairs = md.split("## Pairwise")[1].split("## Details")[0]
    assert f"| {ARM_LABELS['shielded']} − {ARM_LABELS['unshielded']} | 2 |" in pairs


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


def test_other_settings_are_refused_and_leave_every_file_unchanged(copy_of: Path) -> None:
    before = {p: p.read_bytes() for p in copy_of.rglob("*") if p.is_file()}
    for changed, name in (
        ({"timesteps": 256}, "timesteps"),
        ({"eval_episodes": 3}, "eval_episodes"),
    ):
        with pytest.raises(AgentInputError, match=f"other settings: {name}: ") as err:
            cmp.compare(ARMS, [0, 1], out_dir=copy_of, run_fn=_never, **{**OPTIONS, **changed})
        assert "--force" in str(err.value)
    with pytest.raises(AgentInputError, match=r"hyperparams\.n_epochs: 1 -> 2"):
        cmp.compare(
            ARMS,
            [0, 1],
            out_dir=copy_of,
            run_fn=_never,
            **{**OPTIONS, "overrides": {**TINY, "n_epochs": 2}},
        )
    after = {p: p.read_bytes() for p in copy_of.rglob("*") if p.is_file()}
    assert after == before


def test_results_of_another_identity_are_refused_naming_it(
    copy_of: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A folder made under another results version is refused (what differs named, nothing
    changed); ``force`` keeps it aside."""
    import agents.identity

    before = {p: p.read_bytes() for p in copy_of.rglob("*") if p.is_file()}
    version = agents.identity.RESULTS_VERSION
    monkeypatch.setattr(agents.identity, "RESULTS_VERSION", version + 1)
    with pytest.raises(
        AgentInputError, match=rf"identity\.results_version: {version} -> {version + 1}"
    ):
        cmp.compare(ARMS, [0, 1], out_dir=copy_of, run_fn=_never, **OPTIONS)
    assert {p: p.read_bytes() for p in copy_of.rglob("*") if p.is_file()} == before
    cmp.compare(["penalty"], [0], out_dir=copy_of, force=True, **OPTIONS)
    kept = [p for p in copy_of.parent.iterdir() if p.name.startswith("copy.old-")]
    assert len(kept) == 1
    assert {kept[0] / p.relative_to(copy_of) for p in before} == {
        p for p in kept[0].rglob("*") if p.is_file()
    }


def test_another_shield_setting_of_one_arm_is_refused(copy_of: Path, tmp_path: Path) -> None:
    """An arm's own settings (the shielded arm's shield_kwargs, here from another YAML) are
    recorded per arm, so a folder is never reused with them changed, even for an arm it holds
    no run of yet, and nothing in it is overwritten."""
    from agents.training.config import DEFAULT_HYPERPARAMS, shielded_arm_shield_kwargs

    recorded = json.loads((copy_of / "settings.json").read_text())
    assert set(recorded["arms"]) >= {"unshielded", "shielded", "penalty", "penalty_pid", "ppo_lag"}
    assert recorded["arms"]["shielded"]["shield_kwargs"] == shielded_arm_shield_kwargs()
    assert recorded["arms"]["penalty"]["penalty_lambda"] == 10.0
    assert "shield_kwargs" not in recorded  # not one arm's value standing in for all
    text = Path(DEFAULT_HYPERPARAMS).read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("  shield_kwargs: {"))
    other = tmp_path / "ppo.yml"
    other.write_text(text.replace(line, "  shield_kwargs: {backup_band_rate: -0.3}"))
    before = {p: p.read_bytes() for p in copy_of.rglob("*") if p.is_file()}
    for arms in (["shielded"], ["penalty_pid"]):
        with pytest.raises(
            AgentInputError, match=r"arms\.shielded\.shield_kwargs\.backup_band_rate"
        ):
            cmp.compare(
                arms, [0], out_dir=copy_of, run_fn=_never, hyperparams_path=other, **OPTIONS
            )
    assert {p: p.read_bytes() for p in copy_of.rglob("*") if p.is_file()} == before


def test_force_keeps_the_old_folder_under_a_new_name(copy_of: Path) -> None:
    old_summary = (copy_of / "summary.json").read_bytes()
    summary = cmp.compare(
        ["penalty"], [0], out_dir=copy_of, force=True, **{**OPTIONS, "eval_episodes": 1}
    )
    kept = [p for p in copy_of.parent.iterdir() if p.name.startswith("copy.old-")]
    assert len(kept) == 1 and (kept[0] / "summary.json").read_bytes() == old_summary
    assert list(summary["arms"]) == ["penalty"] and summary["arms"]["penalty"]["n_seeds"] == 1


def test_a_subset_of_arms_adds_to_the_summary(finished, copy_of: Path) -> None:
    summary = cmp.compare(["penalty"], [0, 1], out_dir=copy_of, run_fn=_never, **OPTIONS)
    assert list(summary["arms"]) == REPORTED
    assert summary["arms"] == finished[1]["arms"]
    # so does a subset of seeds: seed 1's runs stay, on their own episodes
    summary = cmp.compare(["penalty"], [0], out_dir=copy_of, run_fn=_never, **OPTIONS)
    assert summary["arms"] == finished[1]["arms"]
    assert summary["protocol"]["seeds_in_summary"] == [0, 1]
    # a new seed of one arm runs only that run and joins the others
    calls: list[str] = []

    def counting(task, queue):
        calls.append(task.config.name)
        return execute_task(task, queue)

    summary = cmp.compare(["shielded"], [2], out_dir=copy_of, run_fn=counting, **OPTIONS)
    assert calls == ["shielded-seed2"]
    assert summary["arms"]["shielded"]["seeds"] == [0, 1, 2]
    assert summary["arms"]["unshielded"]["seeds"] == [0, 1]


def test_out_that_is_a_file_or_not_writable_is_one_clear_error(tmp_path: Path, monkeypatch) -> None:
    afile = tmp_path / "results"
    afile.write_text("not a folder")
    with pytest.raises(AgentInputError, match="exists and is a file"):
        cmp.compare(ARMS, [0], out_dir=afile, run_fn=_never, **OPTIONS)
    with pytest.raises(AgentInputError, match="is a file, not a folder"):
        cmp.compare(ARMS, [0], out_dir=afile / "sub", run_fn=_never, **OPTIONS)
    # a folder we may not write (tests may run as root, for whom chmod does not lock: ask the
    # permission check itself to say no)
    import agents.results_dir

    monkeypatch.setattr(agents.results_dir.os, "access", lambda path, mode: False)
    with pytest.raises(AgentInputError, match="is not writable"):
        cmp.compare(ARMS, [0], out_dir=tmp_path / "new" / "out", run_fn=_never, **OPTIONS)
    assert not (tmp_path / "new").exists()
    assert afile.read_text() == "not a folder"


def test_failures_keep_finished_runs(copy_of: Path) -> None:
    for name in ("penalty-seed0", "penalty-seed1"):
        (copy_of / "runs" / f"{name}.json").unlink()

    def flaky(task, queue):
        if task.config.seed == 0:
            raise RuntimeError("worker lost")
        return execute_task(task, queue)

    lines: list[str] = []
    with pytest.raises(CompareError, match="penalty-seed0: RuntimeError: worker lost"):
        cmp.compare(ARMS, [0, 1], out_dir=copy_of, run_fn=flaky, status=lines.append, **OPTIONS)
    assert (copy_of / "runs" / "penalty-seed1.json").exists()
    assert not (copy_of / "runs" / "penalty-seed0.json").exists()
    assert any("penalty-seed0 failed: RuntimeError" in line for line in lines)


def test_status_lines_per_finished_run_and_heartbeat(tmp_path: Path) -> None:
    lines: list[str] = []

    def slow(task, queue):
        time.sleep(0.3)
        return execute_task(task, queue)

    cmp.compare(
        ["unshielded"],
        [0, 1],
        out_dir=tmp_path,
        run_fn=slow,
        status=lines.append,
        heartbeat_s=0.1,
        **OPTIONS,
    )
    finished = [line for line in lines if "finished:" in line]
    assert [line.split("finished: ")[1].split(":")[0] for line in finished] == [
        "unshielded seed 0",
        "unshielded seed 1",
    ]
    assert all("steps/s" in line and "train cost" in line for line in finished)
    # each finished run and each heartbeat carry done/total, rate and ETA over the env steps
    total = 2 * 128
    assert all(f"/{total:,} env steps (" in line and "ETA" in line for line in finished)
    heartbeats = [line for line in lines if "finished" not in line and "done:" not in line]
    assert heartbeats and all("unshielded " in h and "/2 runs" in h for h in heartbeats)
    assert lines[-1].startswith(f"[compare] done: {total:,}/{total:,} env steps in ")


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
        cmp,
        "compare",
        functools.partial(
            real, overrides=TINY, max_episode_steps=64, run_fn=_never, oracle_fn=stand_in_oracle
        ),
    )
    parser = argparse.ArgumentParser()
    cmp.add_compare_parser(parser.add_subparsers())
    argv = ["compare", "--out", str(copy_of), "--seeds", "2", "--timesteps", "128"]
    argv += ["--n-envs", "1", "--eval-episodes", "2", "--workers", "1", "--no-progress"]
    args = parser.parse_args([*argv, "--arms", "penalty"])
    defaults = parser.parse_args(["compare"])
    assert defaults.arms == "unshielded,shielded,ppo_lag,cppo_pid" and defaults.backend == "local"
    assert defaults.penalty_lambda == 10.0 and defaults.cost_limit == 0.0
    assert args.handler(args) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("[")]
    assert lines[0].split()[:2] == ["arm", "seeds"]
    rows = lines[2:-1]  # the folder's every arm, then the anchors, by name
    assert len(rows) == len(ROWS)
    assert all(row.startswith(ARM_LABELS[a]) for row, a in zip(rows, ROWS, strict=True))
    assert lines[-1].startswith("results: ")
    # other settings are refused before any work, naming them: exit status 2 from safe-exo
    args = parser.parse_args([*argv, "--penalty-lambda", "3"])
    with pytest.raises(AgentInputError, match=r"penalty_lambda: 10\.0 -> 3\.0"):
        args.handler(args)


def test_parse_seeds_and_arms() -> None:
    assert cmp.parse_seeds("3") == [0, 1, 2]
    assert cmp.parse_seeds("0,4,7") == [0, 4, 7]
    assert cmp.parse_seeds("7,") == [7]
    assert cmp.parse_seeds(2) == [0, 1]
    assert cmp.parse_seeds("0,") == [0]
    for bad in ("0", "a", "1,1", "-1,2", "", ","):
        with pytest.raises(AgentInputError, match="--seeds"):
            cmp.parse_seeds(bad)
    # a lone number is a count: '0' says so and shows how to ask for seed 0
    with pytest.raises(AgentInputError, match=r"--seeds 0 is read as a count .* write '0,'"):
        cmp.parse_seeds("0")
    assert cmp.parse_arms("shielded, penalty") == ["shielded", "penalty"]
    with pytest.raises(AgentInputError, match="--arms must be distinct names"):
        cmp.parse_arms("shielded,oops")
    with pytest.raises(AgentInputError, match=r"\['lagrangian'\] renamed \['penalty_pid'\]"):
        cmp.parse_arms("shielded,lagrangian")


def test_seeds_of_the_protocols_tuning_set_are_refused(tmp_path: Path) -> None:
    from agents.comparison.protocol import ProtocolError

    out = tmp_path / "out"
    with pytest.raises(ProtocolError, match="overlap"):
        cmp.compare(["shielded"], [1000], out_dir=out, **OPTIONS)
    assert not out.exists()


def cmp_quick() -> tuple[int, int, int]:
    """--quick: at least 2 seeds (an interval), fewer steps and episodes than the default."""
    q = cmp.QUICK
    assert q["seeds"] >= 2 and q["timesteps"] < 600_000 and q["eval_episodes"] < 100
    return q["seeds"], q["timesteps"], q["eval_episodes"]


def test_quick_and_default_options_of_the_cli(monkeypatch, tmp_path: Path) -> None:
    seen: list[dict] = []

    def capture(arms, seeds, **kwargs):
        seen.append({"arms": arms, "seeds": seeds, **kwargs})
        raise CompareError("stop here")

    monkeypatch.setattr(cmp, "compare", capture)
    parser = argparse.ArgumentParser()
    cmp.add_compare_parser(parser.add_subparsers())
    for argv in (["compare"], ["compare", "--quick"], ["compare", "--quick", "--seeds", "3"]):
        assert parser.parse_args(argv).handler(parser.parse_args(argv)) == 1
    default, quick, quick3 = seen[-3:]
    # the protocol's reported sets: seeds 0..9, 100 episodes per run; d = 0
    assert default["seeds"] == 10 and default["timesteps"] is None
    assert default["eval_episodes"] == 100 and default["out_dir"] == "runs/compare"
    assert default["arms"] == "unshielded,shielded,ppo_lag,cppo_pid"
    assert default["cost_limit"] == 0.0
    assert (quick["seeds"], quick["timesteps"], quick["eval_episodes"]) == cmp_quick()
    assert quick["out_dir"] == "runs/compare-quick"
    assert quick3["seeds"] == "3"


def test_zero_workers_is_refused_before_any_file_is_written(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(AgentInputError, match="--workers must be an integer >= 1, got 0"):
        cmp.compare(["shielded"], 1, out_dir=out, workers=0)
    assert not out.exists()


def test_compare_help_prints_percent_signs_as_they_read() -> None:
    from agents.cli import build_parser

    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    text = sub.choices["compare"].format_help()
    assert "95% CIs" in text and "%%" not in text


def test_reuse_from_copies_the_runs_these_settings_would_make_and_trains_the_rest(
    finished, tmp_path: Path
) -> None:
    src, _ = finished
    calls: list[str] = []

    def counting(task, queue):
        calls.append(task.config.name)
        return execute_task(task, queue)

    out = tmp_path / "d25"
    lines: list[str] = []
    options = {**OPTIONS, "cost_limit": 25.0}
    summary = cmp.compare(
        ARMS, [0, 1], out_dir=out, run_fn=counting, reuse_from=src, log=lines.append, **options
    )
    # only the arm with a cost limit is another run at d = 25; the rest are the same runs
    assert sorted(calls) == ["ppo_lag-seed0", "ppo_lag-seed1"]
    copied = [n for n in _runs(src) if not n.startswith("ppo_lag")]
    assert any(f"{len(copied)} finished run(s) of the same settings copied" in ln for ln in lines)
    for name in copied:
        assert (out / "runs" / f"{name}.json").read_bytes() == (
            src / "runs" / f"{name}.json"
        ).read_bytes()
        assert (out / "models" / f"{name}.zip").read_bytes() == (
            src / "models" / f"{name}.zip"
        ).read_bytes()
    assert summary["config"]["cost_limit"] == 25.0
    assert json.loads((out / "oracles.json").read_text()) == json.loads(
        (src / "oracles.json").read_text()
    )
    with pytest.raises(AgentInputError, match="not a compare folder"):
        cmp.compare(ARMS, [0], out_dir=tmp_path / "x", reuse_from=tmp_path / "nothing", **OPTIONS)
