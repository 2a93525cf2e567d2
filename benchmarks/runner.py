"""The benchmark runner: every benchmark module run in one process, one JSON and one Markdown
report.

Each :class:`Suite` names a module and its ``func(quick=...) -> dict``. :func:`run_benchmarks`
runs the chosen suites in :data:`SUITES` order and writes ``DIR/benchmarks.json`` (every
result, machine information, per-suite status) and ``DIR/benchmarks.md``
(:func:`benchmarks.report.render_markdown`). A module that is missing or raises is recorded with
its error and the others still run; the exit status is then 1.
"""

from __future__ import annotations

import importlib
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.progress import Progress
from benchmarks import rows
from benchmarks.report import NOISE_NOTE, machine_info, render_markdown
from shields.fileio import atomic_write_text, jsonable, write_json

SCHEMA_VERSION = 1
DEFAULT_OUT = Path("runs") / "benchmarks"


@dataclass(frozen=True)
class Suite:
    """One benchmark: ``module.func(quick=...) -> dict``, turned into rows by ``rows``.

    :param name: the suite's name (``--only NAME``).
    :param module: the module's dotted name.
    :param func: the function to call in it.
    :param description: one line for the logs and the report.
    :param rows: the adapter from the result to table rows (None:
        :func:`benchmarks.rows.generic_rows`).
    """

    name: str
    module: str
    func: str
    description: str
    rows: Callable[[dict[str, Any]], list[rows.Row]] | None = None


_B = "benchmarks."
#: Every suite, in the order they run (cheap ones first; training imports torch).
SUITES: dict[str, Suite] = {
    s.name: s
    for s in (
        Suite("env", _B + "bench_env", "run", "SafeExo-v0 step vs Pendulum-v1 step", rows.env_rows),
        Suite(
            "shield",
            _B + "bench_shield",
            "run_single",
            "shielded vs unshielded step, single env",
            rows.shield_rows,
        ),
        Suite(
            "vector",
            _B + "bench_shield",
            "run_vector",
            "vector env and vector shield per env-step, N = 1, 8, 64, 512",
            rows.vector_rows,
        ),
        Suite(
            "lanes",
            _B + "bench_lanes",
            "run",
            "a lane rule's constants as Python floats vs 0-d arrays",
        ),
        Suite(
            "norms",
            _B + "bench_norms",
            "run",
            "composite-norm evaluations vs the cvxpy SDP oracle",
            rows.norm_rows,
        ),
        Suite(
            "synthesis",
            _B + "bench_synthesis",
            "run",
            "synthesis time, paper plant and third-order plant",
            rows.synthesis_rows,
        ),
        Suite(
            "verify",
            _B + "bench_verify",
            "run",
            "safe-exo verify's Monte Carlo throughput through the batched path",
        ),
        Suite(
            "pi",
            _B + "bench_pi",
            "run",
            "hand-written PI, unshielded and shielded, vs the clairvoyant optimum",
        ),
        Suite(
            "training",
            _B + "bench_training",
            "run",
            "PPO training throughput, shielded vs unshielded",
            rows.training_rows,
        ),
    )
}


def run_suite(suite: Suite, quick: bool) -> dict[str, Any]:
    """Run one suite; never raises for the suite's own failures (they are recorded).

    :param suite: the suite.
    :param quick: ask the module for short runs.
    :return: the suite's report entry: ``status`` (``ok``, ``missing`` or ``error``),
        ``error``, ``seconds``, ``result`` and its ``rows``.
    :raises TypeError: if the suite's result is not a dict (a bug in the suite, not
        a failure it records).
    """
    entry: dict[str, Any] = {
        "description": suite.description,
        "module": suite.module,
        "function": suite.func,
        "status": "ok",
        "error": None,
    }
    t0 = time.perf_counter()
    try:
        module = importlib.import_module(suite.module)
        fn = getattr(module, suite.func)
        result = fn(quick=quick)
        if not isinstance(result, dict):
            raise TypeError(
                f"{suite.module}.{suite.func} returned {type(result).__name__}, expected a dict"
            )
        result = jsonable(result)  # a value JSON cannot hold fails this suite, not the report
    except Exception as exc:
        missing = isinstance(exc, ModuleNotFoundError) and exc.name == suite.module
        entry.update(
            status="missing" if missing else "error",
            error=f"module {suite.module} is not present"
            if missing
            else f"{type(exc).__name__}: {exc}",
            traceback=None if missing else traceback.format_exc(),
            seconds=time.perf_counter() - t0,
            rows=[],
        )
        return entry
    entry["seconds"] = time.perf_counter() - t0
    entry["result"] = result
    try:
        entry["rows"] = (suite.rows or (lambda r: rows.generic_rows(suite.name, r)))(result)
    except Exception as exc:  # a changed result shape must not lose the result itself
        entry["table_error"] = f"{type(exc).__name__}: {exc}"
        entry["rows"] = rows.generic_rows(suite.name, result)
    return entry


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run_benchmarks(
    names: Sequence[str] | None, *, quick: bool, out: Path, command: str = "python -m benchmarks"
) -> tuple[dict[str, Any], int]:
    """Run the named suites (all if None) in :data:`SUITES` order and write both files.

    :param names: the suites to run (None or empty: all).
    :param quick: ask every module for short runs.
    :param out: the directory of ``benchmarks.json`` and ``benchmarks.md``.
    :param command: the command line recorded in the report.
    :return: ``(report, exit_status)``; the status is 1 when a suite is missing or failed.
    """
    wanted = list(SUITES) if not names else [n for n in SUITES if n in set(names)]
    report: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "command": command,
        "quick": bool(quick),
        "note": NOISE_NOTE,
        "machine": machine_info(),
        "suites": {},
        "table": [],
    }
    t0 = time.perf_counter()
    progress = Progress(
        "benchmarks",
        len(wanted),
        "suites",
        terminal=sys.stderr.isatty(),
        emit=_to_stderr,
        detail=lambda: f"running {current[0]}",
    )
    current = [""]
    with progress:
        for i, name in enumerate(wanted, 1):
            current[0] = name
            _to_stderr(f"[{i}/{len(wanted)}] {name}: {SUITES[name].description} ...")
            entry = run_suite(SUITES[name], quick)
            error = f": {entry['error']}" if entry["error"] else ""
            progress.advance(1)
            progress.finished(f"{name} {entry['status']} in {entry['seconds']:.1f} s{error}")
            report["table"] += entry.pop("rows")
            report["suites"][name] = entry
    report["total_seconds"] = time.perf_counter() - t0
    report["failed"] = [n for n, s in report["suites"].items() if s["status"] != "ok"]
    report["machine"]["load_average_end"] = machine_info()["load_average"]
    report = jsonable(report)
    out = Path(out)
    write_json(out / "benchmarks.json", report)
    atomic_write_text(out / "benchmarks.md", render_markdown(report))
    return report, 1 if report["failed"] else 0
