"""``safe-exo compare``: arms × seeds of PPO, in parallel, with resumable, atomic results.

Files under ``--out DIR``:

- ``runs/<arm>-seed<k>.json``: one run's config, config hash, training figures and history,
  evaluation (and, for ``unshielded``, the evaluation under the shield); written as soon as the
  run ends, after ``models/<arm>-seed<k>.zip`` (the final model);
- ``checkpoints/<arm>-seed<k>/model_<t>_steps.zip`` and ``tb/<arm>-seed<k>_<i>/`` (TensorBoard);
- ``summary.json``, ``summary.csv``, ``summary.md``, ``runs.csv`` and ``plots/*.png``, written
  by :func:`agents.summary.write_summary`.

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
from agents.config import ARMS, DEFAULT_PENALTY_LAMBDA, DEPLOY_ARM, RunConfig, make_run_config
from agents.errors import AgentInputError, CompareError
from agents.io import read_json
from agents.summary import format_table, summarize, text_table, write_summary
from agents.train import RunOutput, RunTask, execute_task
from shields.fileio import atomic_write_bytes, write_json

DEFAULT_ARMS = ARMS
DEFAULT_SEEDS = 2
DEFAULT_OUT = "runs/compare"


def parse_seeds(text: str | int | Sequence[int]) -> list[int]:
    """The seeds of ``--seeds``: ``"3"`` -> ``[0, 1, 2]`` (a count); ``"0,4,7"`` or ``"7,"``
    -> that list.

    :param text: a count or a comma-separated list (or an int, or a sequence of ints).
    :return: distinct seeds >= 0, at least one.
    :raises AgentInputError: for anything else.
    """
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
    """The training arms of ``--arms`` (``DEPLOY_ARM`` comes with ``unshielded``).

    :param text: comma-separated names from :data:`~agents.config.ARMS` (or a sequence).
    :return: the distinct arms, in the order given.
    :raises AgentInputError: for an unknown, repeated or missing arm.
    """
    arms = [a.strip() for a in text.split(",")] if isinstance(text, str) else list(text)
    arms = [a for a in arms if a]
    bad = [a for a in arms if a not in ARMS]
    if not arms or bad or len(set(arms)) != len(arms):
        raise AgentInputError(
            f"--arms must be distinct names from {list(ARMS)} (the {DEPLOY_ARM!r} evaluation is "
            f"added with 'unshielded'), got {text!r}"
        )
    return arms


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

    :param arms: training arms (see :func:`parse_arms`).
    :param seeds: training seeds or their count (see :func:`parse_seeds`).
    :param out_dir: the output directory (see the module docstring).
    :param timesteps: training env steps per run (None: the YAML's).
    :param n_envs: training envs per run (None: the YAML's).
    :param eval_episodes: evaluation episodes per run.
    :param workers: parallel runs (local processes, or the CPUs of a new local Ray instance).
    :param backend: one of :data:`agents.backends.BACKENDS`.
    :param address: the Ray cluster address (backend ``ray``; None: a local instance).
    :param penalty_lambda: λ of the penalty arm.
    :param progress: show progress bars.
    :param hyperparams_path: the YAML file (None: the packaged one).
    :param overrides: PPO keyword arguments replacing the file's.
    :param max_episode_steps: override of the env's time limit.
    :param env_kwargs: keyword arguments of ``gymnasium.make`` for every arm's env.
    :param checkpoint_freq: timesteps between checkpoints (0: final model only).
    :param tensorboard: write TensorBoard logs.
    :param run_fn: the run function handed to the backend (a top-level function for the
        process and Ray backends).
    :param log: receives the messages for the user (resuming, ...).
    :return: the summary (see :mod:`agents.summary`), as written to ``summary.json``.
    :raises CompareError: if some runs failed (the others are saved).
    """
    arms = parse_arms(arms)
    seeds = parse_seeds(seeds)
    out = Path(out_dir)
    configs = [
        make_run_config(
            arm,
            seed,
            timesteps=timesteps,
            n_envs=n_envs,
            eval_episodes=eval_episodes,
            penalty_lambda=penalty_lambda,
            hyperparams_path=hyperparams_path,
            overrides=overrides,
            max_episode_steps=max_episode_steps,
            env_kwargs=env_kwargs,
        )
        for arm in arms
        for seed in seeds
    ]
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
            config=c,
            checkpoint_dir=str(out / "checkpoints" / c.name),
            checkpoint_freq=checkpoint_freq,
            tensorboard_dir=str(out / "tb") if tensorboard else None,
            progress_bar=progress and serial,
        )
        for c in pending
    ]
    bar = progress and not serial and bool(tasks)
    failures = _execute(tasks, out, results, run_fn, backend, workers, address, bar)
    if failures:
        lines = "; ".join(f"{name}: {type(e).__name__}: {e}" for name, e in failures)
        raise CompareError(f"{len(failures)} run(s) failed (finished ones are saved): {lines}")
    ordered = [results[c.name] for c in configs]
    summary = summarize(ordered, arms)
    summary["config"] = {
        "arms": arms,
        "seeds": seeds,
        "configs": {c.name: c.to_dict() for c in configs},
    }
    write_summary(out, ordered, arms, summary)
    return summary


def _execute(
    tasks: list[RunTask],
    out: Path,
    results: dict[str, dict[str, Any]],
    run_fn: Callable[[RunTask, Any], RunOutput],
    backend: str,
    workers: int,
    address: str | None,
    bar: bool,
) -> list[tuple[str, BaseException]]:
    """Run ``tasks`` on the backend, saving each run's model and JSON as soon as it ends."""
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
        stream = backends.run_tasks(
            run_fn,
            tasks,
            backend=backend,
            workers=workers,
            address=address,
            progress=hook if bar else None,
        )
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
    """The steps SB3 will take: ``timesteps`` rounded up to whole rollouts (SB3's n_steps
    default is 2048)."""
    per_rollout = int(config.hyperparams.get("n_steps", 2048)) * config.n_envs
    return math.ceil(config.timesteps / per_rollout) * per_rollout


def add_compare_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``safe-exo compare``: shielded vs unshielded vs penalty PPO over seeds.

    :param subparsers: the ``add_subparsers()`` object of the ``safe-exo`` parser.
    :return: the subcommand's parser (its ``handler`` returns the exit status).
    """
    p = subparsers.add_parser(
        "compare",
        help="compare arms of PPO over seeds (resumable)",
        description="Train and evaluate every arm × seed of PPO (in parallel), then write "
        "summary.json/.csv/.md, runs.csv and plots to OUT. Finished runs with the same "
        "settings are reused, so an interrupted comparison resumes.",
    )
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
    p.set_defaults(handler=_run_compare)
    return p


def _run_compare(args: argparse.Namespace) -> int:
    try:
        summary = compare(
            args.arms,
            args.seeds,
            out_dir=args.out,
            timesteps=args.timesteps,
            n_envs=args.n_envs,
            eval_episodes=args.eval_episodes,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            penalty_lambda=args.penalty_lambda,
            progress=not args.no_progress,
            hyperparams_path=args.hyperparams,
            checkpoint_freq=args.checkpoint_freq,
        )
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
