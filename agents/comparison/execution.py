"""Executing a comparison's runs: on a backend, each result saved as soon as it ends, with
progress (:mod:`agents.progress`).

On a terminal a tqdm bar counts the env steps trained. Elsewhere (a log file, CI),
:func:`execute` reports one line per finished run (:func:`run_line`: arm, seed, steps/s,
training cost, evaluation cost and return, then done/total, rate and ETA), a heartbeat every
``heartbeat_s`` seconds (30 by default) with the same figures and a per-arm breakdown of runs
and env steps, and a last line with the total time.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents import backends
from agents.progress import HEARTBEAT_S, Progress, print_line
from agents.training.train import rounded_steps

if TYPE_CHECKING:
    from agents.training.train import RunOutput, RunTask

__all__ = ["HEARTBEAT_S", "execute", "print_line", "run_line"]


def run_line(result: Mapping[str, Any], done: int, total: int) -> str:
    """The status line of a finished run.

    :param result: the run's results.
    :param done: runs finished so far (this one included).
    :param total: runs of this invocation.
    :return: one line: arm, seed, steps/s, training cost and the evaluation figures.
    """
    train, ev, timing = result["train"], result["eval"], result["timing"]
    rate = timing.get("train_steps_per_s")
    return (
        f"run {done}/{total} finished: {result['arm']} seed {result['seed']}: "
        f"{train['timesteps']:,} steps at {rate or 0:,.0f} steps/s; train cost "
        f"{train['cost_total']:g}; eval cost/episode {ev['cost_mean']:.2f}, return "
        f"{ev['return_mean']:.2f}"
    )


def execute(
    tasks: list[RunTask],
    out: Path,
    results: dict[str, dict[str, Any]],
    run_fn: Callable[[RunTask, Any], RunOutput],
    backend: str,
    workers: int,
    address: str | None,
    bar: bool,
    status: Callable[[str], None] | None,
    heartbeat_s: float,
) -> list[tuple[str, BaseException]]:
    """Run ``tasks`` on the backend, saving each run's model and JSON as soon as it ends.

    :param tasks: the runs to execute.
    :param out: the results folder (``models/`` and ``runs/`` go there).
    :param results: finished results by run name; each new one is added.
    :param run_fn: the run function handed to the backend.
    :param backend: one of :data:`agents.backends.BACKENDS`.
    :param workers: parallel runs.
    :param address: the Ray cluster address.
    :param bar: show a tqdm bar of the env steps.
    :param status: receives one line per finished run and the heartbeats (None: nothing).
    :param heartbeat_s: seconds between heartbeats.
    :return: the failed runs, ``(name, exception)``.
    """
    from shields.fileio import atomic_write_bytes, write_json

    totals = [rounded_steps(t.config) for t in tasks]
    seen: dict[str, int] = {}
    finished: dict[str, int] = {}

    def breakdown() -> str:
        parts = []
        for arm in dict.fromkeys(t.config.arm for t in tasks):
            mine = [
                (t.config.name, n)
                for t, n in zip(tasks, totals, strict=True)
                if t.config.arm == arm
            ]
            runs = sum(finished.get(name, 0) for name, _ in mine)
            steps = sum(seen.get(name, 0) for name, _ in mine)
            parts.append(
                f"{arm} {runs}/{len(mine)} runs, {steps:,}/{sum(n for _, n in mine):,} steps"
            )
        return "; ".join(parts)

    progress = Progress(
        "compare",
        sum(totals),
        "env steps",
        terminal=status is None,
        emit=status if status is not None else print_line,
        heartbeat_s=heartbeat_s,
        detail=breakdown,
        enabled=bar or status is not None,
    )

    def hook(name: str, steps: int) -> None:
        seen[name] = max(steps, seen.get(name, 0))
        progress.update_to(sum(seen.values()))

    failures: list[tuple[str, BaseException]] = []
    with progress:
        stream = backends.run_tasks(
            run_fn, tasks, backend=backend, workers=workers, address=address, progress=hook
        )
        for index, output in stream:
            config = tasks[index].config
            hook(config.name, totals[index])
            finished[config.name] = 1
            done = sum(finished.values())
            if isinstance(output, BaseException):
                failures.append((config.name, output))
                progress.finished(
                    f"run {done}/{len(tasks)} {config.name} failed: "
                    f"{type(output).__name__}: {output}"
                )
                continue
            atomic_write_bytes(out / "models" / f"{config.name}.zip", output.model_zip)
            result = dict(output.result, model_path=f"models/{config.name}.zip")
            write_json(out / "runs" / f"{config.name}.json", result)
            results[config.name] = result
            progress.finished(run_line(result, done, len(tasks)))
    return failures
