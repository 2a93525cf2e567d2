"""``safe-exo compare``: arms × seeds of PPO, in parallel, with resumable, atomic results.

Files under ``--out DIR``:

- ``runs/<arm>-seed<k>.json``: one run's config, config hash, training figures and history,
  evaluation (and, for ``unshielded``, the evaluation under the shield); written as soon as the
  run ends, after ``models/<arm>-seed<k>.zip`` (the final model);
- ``checkpoints/<arm>-seed<k>/model_<t>_steps.zip`` and ``tb/<arm>-seed<k>_<i>/`` (TensorBoard);
- ``summary.json`` (``{"arms": {ARM: {"train_cost_total": ..., "eval_cost_total": ..., ...}}}``,
  totals summed over seeds), ``summary.csv``, ``summary.md``, ``runs.csv`` (one row per run);
- ``plots/train_violations.png``, ``plots/train_return.png``, ``plots/eval_bars.png``.

A run whose JSON exists with the same config hash is not run again, so re-running an
interrupted compare finishes only what is missing. Every file is replaced atomically.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from agents import backends
from agents.io import (
    atomic_write_bytes,
    atomic_write_text,
    markdown_table,
    read_json,
    write_csv,
    write_json,
)
from agents.metrics import AgentInputError, mean_std
from agents.plots import write_plots
from agents.train import (
    ARMS,
    DEFAULT_PENALTY_LAMBDA,
    DEPLOY_ARM,
    RunConfig,
    RunOutput,
    RunTask,
    execute_task,
    make_run_config,
)

DEFAULT_ARMS = ARMS
DEFAULT_SEEDS = 2
DEFAULT_OUT = "runs/compare"

# Per-arm totals, each the sum over seeds of the per-run column without "_total".
TOTALS = (
    "train_timesteps_total", "train_cost_total", "train_violating_steps_total",
    "train_interventions_total", "eval_episodes_total", "eval_cost_total",
    "eval_violating_steps_total",
)  # fmt: skip
# Printed columns: (per-run column, label, format of mean and std over seeds).
TABLE = (
    ("train_cost", "train cost", ".1f"),
    ("train_violating_steps", "train viol. steps", ".1f"),
    ("train_cost_rate", "train cost/1k steps", ".2f"),
    ("eval_cost_mean", "eval cost/ep", ".2f"),
    ("eval_violating_steps_mean", "eval viol. steps/ep", ".2f"),
    ("eval_failure_rate", "eval failure rate", ".2f"),
    ("eval_return_mean", "eval return", ".2f"),
    ("eval_tracking_rmse_mean", "eval RMSE", ".4f"),
    ("eval_intervention_rate", "eval interv. rate", ".3f"),
    ("train_steps_per_s", "train steps/s", ".0f"),
)


class CompareError(RuntimeError):
    """Some runs of a comparison failed; the finished ones are saved and will be skipped."""


def parse_seeds(text: str | int | Sequence[int]) -> list[int]:
    """``"3"`` -> ``[0, 1, 2]`` (a count); ``"0,4,7"`` or ``"7,"`` -> that list."""
    if isinstance(text, int):
        items: list[int] = list(range(text)) if text >= 1 else []
    elif isinstance(text, str):
        parts = [p.strip() for p in text.split(",")]
        try:
            if len(parts) == 1:
                items = list(range(int(parts[0])))
            else:
                items = [int(p) for p in parts if p]
        except ValueError as exc:
            raise AgentInputError(
                f"--seeds must be a count like '2' or a list like '0,3,5', got {text!r}"
            ) from exc
    else:
        items = [int(s) for s in text]
    if not items or any(s < 0 for s in items) or len(set(items)) != len(items):
        raise AgentInputError(f"--seeds must give distinct seeds >= 0 (at least one), got {text!r}")
    return items


def parse_arms(text: str | Sequence[str]) -> list[str]:
    """Comma-separated training arms (``DEPLOY_ARM`` comes with ``unshielded``)."""
    arms = [a.strip() for a in text.split(",")] if isinstance(text, str) else list(text)
    arms = [a for a in arms if a]
    bad = [a for a in arms if a not in ARMS]
    if not arms or bad or len(set(arms)) != len(arms):
        raise AgentInputError(
            f"--arms must be distinct names from {list(ARMS)} (the {DEPLOY_ARM!r} evaluation is "
            f"added with 'unshielded'), got {text!r}"
        )
    return arms


def run_row(result: Mapping[str, Any], *, deployed: bool = False) -> dict[str, Any]:
    """Flatten one run into the scalars of the tables (``deployed``: the shielded evaluation
    of an unshielded run, reported as :data:`DEPLOY_ARM` with the same training)."""
    train, timing = result["train"], result["timing"]
    ev = result["eval_deployed_shielded"] if deployed else result["eval"]
    return {
        "arm": DEPLOY_ARM if deployed else result["arm"],
        "seed": result["seed"],
        "train_timesteps": train["timesteps"],
        "train_cost": train["cost_total"],
        "train_violating_steps": train["violating_steps_total"],
        "train_interventions": train["interventions_total"],
        "train_cost_rate": train["cost_rate"],
        "train_intervention_rate": train["intervention_rate"],
        "train_failure_rate": train["failure_rate"],
        "train_final_return": train["final_return_mean"],
        "eval_episodes": ev["episodes"],
        "eval_cost": ev["cost_total"],
        "eval_cost_mean": ev["cost_mean"],
        "eval_violating_steps": ev["violating_steps_total"],
        "eval_violating_steps_mean": ev["violating_steps_mean"],
        "eval_failure_rate": ev["failure_rate"],
        "eval_return_mean": ev["return_mean"],
        "eval_tracking_rmse_mean": ev["tracking_rmse_mean"],
        "eval_intervention_rate": ev["intervention_rate"],
        "train_steps_per_s": timing["train_steps_per_s"],
    }


ROW_FIELDS = (
    "arm", "seed", "train_timesteps", "train_cost", "train_violating_steps",
    "train_interventions", "train_cost_rate", "train_intervention_rate", "train_failure_rate",
    "train_final_return", "eval_episodes", "eval_cost", "eval_cost_mean", "eval_violating_steps",
    "eval_violating_steps_mean", "eval_failure_rate", "eval_return_mean",
    "eval_tracking_rmse_mean", "eval_intervention_rate", "train_steps_per_s",
)  # fmt: skip
STAT_FIELDS = tuple(f for f in ROW_FIELDS if f not in ("arm", "seed"))


def summarize(results: Sequence[Mapping[str, Any]], arms: Sequence[str]) -> dict[str, Any]:
    """Per-arm totals (summed over seeds) and mean/std over seeds of every per-run scalar."""
    rows_by_arm = rows_by_arm_of(results, arms)
    out: dict[str, Any] = {}
    for arm, rows in rows_by_arm.items():
        entry: dict[str, Any] = {
            "seeds": [r["seed"] for r in rows],
            "n_runs": len(rows),
            "trained_as": "unshielded" if arm == DEPLOY_ARM else arm,
            "evaluated_with_shield": arm in ("shielded", DEPLOY_ARM),
        }
        for total in TOTALS:
            entry[total] = sum(r[total.removesuffix("_total")] for r in rows)
        entry["mean"], entry["std"], entry["per_seed"] = {}, {}, {}
        for f in STAT_FIELDS:
            values = [r[f] for r in rows]
            entry["per_seed"][f] = values
            finite = [v for v in values if v is not None and math.isfinite(v)]
            m, s = mean_std(finite) if finite else (None, None)
            entry["mean"][f], entry["std"][f] = m, s
        out[arm] = entry
    return {"arms": out}


def rows_by_arm_of(
    results: Sequence[Mapping[str, Any]], arms: Sequence[str]
) -> dict[str, list[dict[str, Any]]]:
    """Table rows grouped by reported arm, in order: requested arms, then :data:`DEPLOY_ARM`."""
    order = list(arms) + ([DEPLOY_ARM] if "unshielded" in arms else [])
    grouped: dict[str, list[dict[str, Any]]] = {a: [] for a in order}
    for result in sorted(results, key=lambda r: (r["arm"], r["seed"])):
        if result["arm"] in grouped:
            grouped[result["arm"]].append(run_row(result))
        if result["arm"] == "unshielded" and DEPLOY_ARM in grouped:
            grouped[DEPLOY_ARM].append(run_row(result, deployed=True))
    return {a: rows for a, rows in grouped.items() if rows}


def _fmt(mean: float | None, std: float | None, spec: str) -> str:
    if mean is None:
        return "n/a"
    return f"{mean:{spec}} ± {std:{spec}}"


def format_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Headers and rows (mean ± std over seeds) of the comparison table."""
    headers = ["arm", "seeds", *(label for _, label, _ in TABLE)]
    rows = []
    for arm, e in summary["arms"].items():
        cells = [_fmt(e["mean"][k], e["std"][k], spec) for k, _, spec in TABLE]
        rows.append([arm, str(e["n_runs"]), *cells])
    return headers, rows


def text_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(c)) for c in col) for col in zip(headers, *rows, strict=True)]

    def line(cells: Sequence[Any]) -> str:
        return "  ".join(str(c).ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    lines = [line(headers), line(["-" * w for w in widths]), *(line(r) for r in rows)]
    return "\n".join(lines) + "\n"


def _load_finished(path: Path, config: RunConfig) -> dict[str, Any] | None:
    try:
        result = read_json(path)
    except (FileNotFoundError, ValueError):
        return None
    ok = isinstance(result, dict) and result.get("config_hash") == config.config_hash()
    return result if ok else None


def compare(
    arms: Sequence[str] = DEFAULT_ARMS,
    seeds: Sequence[int] | int = DEFAULT_SEEDS,
    *,
    out_dir: str | Path = DEFAULT_OUT,
    timesteps: int | None = None,
    n_envs: int | None = None,
    eval_episodes: int = 10,
    workers: int = 2,
    backend: str = "local",
    address: str | None = None,
    penalty_lambda: float = DEFAULT_PENALTY_LAMBDA,
    progress: bool = True,
    hyperparams_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    max_episode_steps: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    checkpoint_freq: int = 25_000,
    tensorboard: bool = True,
    run_fn: Callable[[RunTask, Any], RunOutput] = execute_task,
    log: Callable[[str], None] = lambda msg: print(msg, file=sys.stderr),
) -> dict[str, Any]:
    """Run (or resume) the comparison and write every result file; return the summary.

    :param env_kwargs: keyword arguments of ``gymnasium.make`` for every arm's env.
    :param run_fn: the run function handed to the backend (a top-level function for the
        process and Ray backends).
    :raises CompareError: if some runs failed (the others are saved).
    """
    arms = parse_arms(arms)
    seeds = parse_seeds(seeds)
    out = Path(out_dir)
    configs = [
        make_run_config(
            arm, seed, timesteps=timesteps, n_envs=n_envs, eval_episodes=eval_episodes,
            penalty_lambda=penalty_lambda, hyperparams_path=hyperparams_path,
            overrides=overrides, max_episode_steps=max_episode_steps, env_kwargs=env_kwargs,
        )
        for arm in arms for seed in seeds
    ]  # fmt: skip
    results: dict[str, dict[str, Any]] = {}
    for config in configs:
        done = _load_finished(out / "runs" / f"{config.name}.json", config)
        if done is not None:
            results[config.name] = done
    pending = [c for c in configs if c.name not in results]
    if results:
        log(f"resuming in {out}: {len(results)} of {len(configs)} runs already finished")
    serial = backend == "local" and (workers == 1 or len(pending) <= 1)
    tasks = [
        RunTask(
            config=c, checkpoint_dir=str(out / "checkpoints" / c.name),
            checkpoint_freq=checkpoint_freq,
            tensorboard_dir=str(out / "tb") if tensorboard else None,
            progress_bar=progress and serial,
        )
        for c in pending
    ]  # fmt: skip
    failures = _execute(tasks, out, results, run_fn, backend, workers, address,
                        progress and not serial and bool(tasks))  # fmt: skip
    if failures:
        lines = "; ".join(f"{name}: {type(e).__name__}: {e}" for name, e in failures)
        raise CompareError(f"{len(failures)} run(s) failed (finished ones are saved): {lines}")
    ordered = [results[c.name] for c in configs]
    summary = summarize(ordered, arms)
    summary["config"] = {
        "arms": arms, "seeds": seeds, "configs": {c.name: c.to_dict() for c in configs},
    }  # fmt: skip
    _write_outputs(out, ordered, arms, summary)
    return summary


def _execute(
    tasks: list[RunTask], out: Path, results: dict[str, dict[str, Any]], run_fn: Callable,
    backend: str, workers: int, address: str | None, bar: bool,
) -> list[tuple[str, BaseException]]:  # fmt: skip
    from tqdm.auto import tqdm

    totals = [_rounded_steps(t.config) for t in tasks]
    seen: dict[str, int] = {}
    pbar = tqdm(total=sum(totals), unit="step", desc="compare", disable=None) if bar else None

    def hook(name: str, steps: int) -> None:
        if pbar is not None:
            pbar.update(max(0, steps - seen.get(name, 0)))
        seen[name] = max(steps, seen.get(name, 0))

    failures: list[tuple[str, BaseException]] = []
    try:
        stream = backends.run_tasks(run_fn, tasks, backend=backend, workers=workers,
                                    address=address, progress=hook if bar else None)  # fmt: skip
        for index, output in stream:
            config = tasks[index].config
            hook(config.name, totals[index])
            if isinstance(output, BaseException):
                failures.append((config.name, output))
                continue
            atomic_write_bytes(out / "models" / f"{config.name}.zip", output.model_zip)
            result = dict(output.result, model_path=f"models/{config.name}.zip")
            write_json(out / "runs" / f"{config.name}.json", result)
            results[config.name] = result
    finally:
        if pbar is not None:
            pbar.close()
    return failures


def _rounded_steps(config: RunConfig) -> int:
    per_rollout = int(config.hyperparams.get("n_steps", 2048)) * config.n_envs
    return math.ceil(config.timesteps / per_rollout) * per_rollout


def _write_outputs(
    out: Path, results: Sequence[Mapping[str, Any]], arms: Sequence[str], summary: dict[str, Any]
) -> None:
    grouped = rows_by_arm_of(results, arms)
    write_csv(out / "runs.csv", [r for rows in grouped.values() for r in rows], ROW_FIELDS)
    stat_cols = [f"{f}_{s}" for f in STAT_FIELDS for s in ("mean", "std")]
    summary_rows = [
        {"arm": arm, "n_runs": e["n_runs"], **{t: e[t] for t in TOTALS},
         **{f"{f}_{s}": e[s][f] for f in STAT_FIELDS for s in ("mean", "std")}}
        for arm, e in summary["arms"].items()
    ]  # fmt: skip
    write_csv(out / "summary.csv", summary_rows, ["arm", "n_runs", *TOTALS, *stat_cols])
    headers, rows = format_table(summary)
    seeds = summary["config"]["seeds"]
    md = (
        "# safe-exo compare\n\nMean ± std over seeds "
        f"{seeds}; evaluation on fixed seeds, deterministic policy.\n\n"
        + markdown_table(headers, rows)
    )
    atomic_write_text(out / "summary.md", md)
    write_json(out / "summary.json", summary)
    runs_by_arm = {arm: [] for arm in arms}
    for result in results:
        runs_by_arm[result["arm"]].append(result)
    write_plots(out, runs_by_arm, summary["arms"])


def add_compare_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``compare``: shielded vs unshielded vs penalty PPO over seeds."""
    p = subparsers.add_parser("compare", help="compare arms of PPO over seeds (resumable)")
    p.add_argument(
        "--arms",
        default=",".join(DEFAULT_ARMS),
        help=f"comma-separated from {list(ARMS)}; {DEPLOY_ARM} comes with unshielded",
    )
    p.add_argument(
        "--seeds",
        default=str(DEFAULT_SEEDS),
        help="a count ('2' -> seeds 0,1) or a list ('0,3,5'; '7,' for one seed)",
    )
    p.add_argument("--timesteps", type=int, default=None, help="per run (default: the YAML's)")
    p.add_argument("--n-envs", type=int, default=None, help="envs per run (default: the YAML's)")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="parallel runs (local processes, or the CPUs of a new local Ray instance)",
    )
    p.add_argument("--backend", choices=backends.BACKENDS, default="local")
    p.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    p.add_argument("--out", default=DEFAULT_OUT)
    p.add_argument("--penalty-lambda", type=float, default=DEFAULT_PENALTY_LAMBDA)
    p.add_argument("--hyperparams", default=None, help="rl-zoo style YAML (default: packaged)")
    p.add_argument("--checkpoint-freq", type=int, default=25_000, help="timesteps; 0: final only")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=_compare_command)
    return p


def _compare_command(args: argparse.Namespace) -> int:
    try:
        summary = compare(
            args.arms, args.seeds, out_dir=args.out, timesteps=args.timesteps,
            n_envs=args.n_envs, eval_episodes=args.eval_episodes, workers=args.workers,
            backend=args.backend, address=args.address, penalty_lambda=args.penalty_lambda,
            progress=not args.no_progress, hyperparams_path=args.hyperparams,
            checkpoint_freq=args.checkpoint_freq,
        )  # fmt: skip
    except CompareError as exc:
        print(f"safe-exo compare: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            f"safe-exo compare: interrupted; finished runs are saved in {args.out}/runs, "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    headers, rows = format_table(summary)
    sys.stdout.write(text_table(headers, rows))
    sys.stdout.write(f"results: {Path(args.out) / 'summary.json'} (and .csv, .md, plots/)\n")
    return 0
