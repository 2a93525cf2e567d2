"""Executing a comparison's runs: on a backend, each result saved as soon as it ends, with
status lines.

When stdout is not a terminal (a log file, CI), :func:`execute` reports one line per finished
run (:func:`run_line`: arm, seed, steps/s, training cost, evaluation cost and return) and a
heartbeat every ``heartbeat_s`` seconds (30 by default) with the runs finished and env steps
trained so far, so a long comparison never looks stuck.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents import backends

if TYPE_CHECKING:
    from agents.config import RunConfig
    from agents.train import RunOutput, RunTask

HEARTBEAT_S = 30.0


def print_line(text: str) -> None:
    """Print a status line to stdout at once (the default ``status`` off a terminal).

    :param text: the line.
    """
    print(text, flush=True)


class _Heartbeat:
    """Call ``emit(snapshot())`` every ``interval`` seconds from a daemon thread until stopped."""

    def __init__(self, emit: Callable[[str], None], interval: float, snapshot: Callable[[], str]):
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, args=(emit, interval, snapshot))
        self._thread.daemon = True

    def _loop(self, emit: Callable[[str], None], interval: float, snapshot: Callable[[], str]):
        while not self._stop.wait(interval):
            emit(snapshot())

    def __enter__(self) -> _Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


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
        f"[compare] run {done}/{total} finished: {result['arm']} seed {result['seed']}: "
        f"{train['timesteps']} steps at {rate or 0:.0f} steps/s; train cost "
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
    from tqdm.auto import tqdm

    from shields.fileio import atomic_write_bytes, write_json

    totals = [rounded_steps(t.config) for t in tasks]
    seen: dict[str, int] = {}
    finished = [0]
    start = time.monotonic()
    pbar = tqdm(total=sum(totals), unit="step", desc="compare", disable=None) if bar else None

    def hook(name: str, steps: int) -> None:
        if pbar is not None:
            pbar.update(max(0, steps - seen.get(name, 0)))
        seen[name] = max(steps, seen.get(name, 0))

    def snapshot() -> str:
        return (
            f"[compare] {time.monotonic() - start:.0f} s: {finished[0]}/{len(tasks)} runs "
            f"finished, {sum(seen.values())}/{sum(totals)} env steps trained"
        )

    failures: list[tuple[str, BaseException]] = []
    emit = status if status is not None else (lambda _text: None)
    try:
        with _Heartbeat(emit, heartbeat_s, snapshot):
            stream = backends.run_tasks(
                run_fn, tasks, backend=backend, workers=workers, address=address, progress=hook
            )
            for index, output in stream:
                config = tasks[index].config
                hook(config.name, totals[index])
                finished[0] += 1
                if isinstance(output, BaseException):
                    failures.append((config.name, output))
                    emit(f"[compare] run {config.name} failed: {type(output).__name__}: {output}")
                    continue
                atomic_write_bytes(out / "models" / f"{config.name}.zip", output.model_zip)
                result = dict(output.result, model_path=f"models/{config.name}.zip")
                write_json(out / "runs" / f"{config.name}.json", result)
                results[config.name] = result
                emit(run_line(result, finished[0], len(tasks)))
    finally:
        if pbar is not None:
            pbar.close()
    return failures


def rounded_steps(config: RunConfig) -> int:
    """The steps SB3 will take: ``timesteps`` rounded up to whole rollouts (SB3's n_steps
    default is 2048).

    :param config: the run's configuration.
    """
    per_rollout = int(config.hyperparams.get("n_steps", 2048)) * config.n_envs
    return math.ceil(config.timesteps / per_rollout) * per_rollout
