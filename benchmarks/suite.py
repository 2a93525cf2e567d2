"""The benchmark suite: every benchmark module run in one process, one JSON and one Markdown table.

``python -m benchmarks [--quick] [--out DIR] [--only NAME ...]`` (or ``safe-exo bench``) imports
each module of :data:`SUITES`, calls its ``run(quick=...)``-style function, and writes
``DIR/benchmarks.json`` (every result, machine information, per-suite status) and
``DIR/benchmarks.md`` (a table of ratios, each between two figures measured side by side in the
same run). A module that is missing or raises is recorded with its error and the others still
run; the exit status is then 1.

A module may return ``{"rows": [...]}`` in the table's own format (see :func:`make_row`:
``what, a_label, a, b_label, b, unit`` and optionally ``goal, meets_goal, note``); the suites
below whose modules return another shape have an adapter here.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib
import json
import math
import os
import platform
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

Row = dict[str, Any]
SCHEMA_VERSION = 1
DEFAULT_OUT = Path("runs") / "benchmarks"
NOISE_NOTE = (
    "Figures are from a shared, noisy machine (other jobs run beside the benchmark). Each "
    "ratio compares two figures measured side by side in the same run; compare ratios, not "
    "absolute times across runs or machines."
)


def make_row(
    suite: str,
    what: str,
    a: tuple[str, float | None],
    b: tuple[str, float | None],
    unit: str,
    *,
    ratio: float | None = None,
    goal: str | None = None,
    meets_goal: bool | None = None,
    note: str | None = None,
) -> Row:
    """One table row comparing ``a = (label, value)`` with ``b``; ``ratio = a / b`` when both
    values are given."""
    if a[1] is not None and b[1] is not None:
        ratio = float(a[1]) / float(b[1])
    return {
        "suite": suite,
        "what": what,
        "a_label": a[0],
        "a": a[1],
        "b_label": b[0],
        "b": b[1],
        "unit": unit,
        "ratio": ratio,
        "goal": goal,
        "meets_goal": meets_goal,
        "note": note,
    }


# -- adapters: a module's result -> table rows ---------------------------------------------------
def _env_rows(r: dict[str, Any]) -> list[Row]:
    claims = r.get("claims", {})
    rows = [
        make_row(
            "env",
            "SafeExo-v0 step vs Pendulum-v1 step (gymnasium.make)",
            ("SafeExo-v0", r["safeexo_us"]),
            ("Pendulum-v1", r["pendulum_us"]),
            "µs/step",
            goal="≤ 1×",
            meets_goal=claims.get("step_no_dearer_than_pendulum"),
            note=f"one reset {r['safeexo_reset_us']:.0f} µs",
        )
    ]
    for n, v in r["vector"].items():
        at_goal = int(n) == 64
        rows.append(
            make_row(
                "env",
                f"single env vs native vector env per env-step, N = {n}, episode resets included",
                ("single", r.get("safeexo_with_resets_us", r["safeexo_us"])),
                ("vector", v["us_per_env_step"]),
                "µs/env-step",
                goal="≥ 10×" if at_goal else None,
                meets_goal=claims.get("vector64_at_least_10x") if at_goal else None,
                note=(
                    f"without resets {v['speedup_vs_single_steady']:.3g}×"
                    if "speedup_vs_single_steady" in v
                    else None
                ),
            )
        )
    return rows


def _shield_rows(r: dict[str, Any]) -> list[Row]:
    rows = [
        make_row(
            "shield",
            "shielded vs unshielded step, single env (gymnasium.make)",
            ("shielded", r["shielded_us_per_step"]),
            ("unshielded", r["unshielded_us_per_step"]),
            "µs/step",
            goal=f"≤ {r['ratio_goal']}×",
            meets_goal=r["meets_goal"],
            note=f"clock {r['clock']}; by wall clock {r['wall']['ratio']:.2f}×",
        )
    ]
    if "third_order" in r:
        t = r["third_order"]
        rows.append(
            make_row(
                "shield",
                "shielded vs unshielded step, the third-order example (16 vertices, n = 3)",
                ("shielded", t["shielded_us_per_step"]),
                ("unshielded", t["unshielded_us_per_step"]),
                "µs/step",
                note=f"adds {t['added_us_per_step']:.3g} µs/step; clock {t['clock']}",
            )
        )
    return rows


def _vector_rows(r: dict[str, Any]) -> list[Row]:
    goal, rows = r["goal"], []
    for c in r["cases"]:
        at_goal = c["num_envs"] == goal["num_envs"]
        rows.append(
            make_row(
                "vector",
                f"vector shield vs vector env, N = {c['num_envs']}",
                ("shield", c["shield_us_per_env_step"]),
                ("env", c["env_us_per_env_step"]),
                "µs/env-step",
                goal=f"≤ {goal['added_us_goal']:g} µs added" if at_goal else None,
                meets_goal=goal["meets_goal"] if at_goal else None,
                note=f"adds {c['added_us_per_env_step']:.3g} µs/env-step; clock {c['clock']}",
            )
        )
    return rows


def _norm_rows(r: dict[str, Any]) -> list[Row]:
    return [
        make_row(
            "norms",
            f"SDP oracle vs CompositeNorm.into, {x['case']}, batch {x['batch']}",
            ("oracle", 1e6 / x["oracle_evals_per_s"]),
            ("CompositeNorm", x["us_per_call_into"] / x["batch"]),
            "µs/eval",
            note=f"max rel. error {x['max_rel_err_vs_oracle']:.1e}",
        )
        for x in r["rows"]
    ]


def _synthesis_rows(r: dict[str, Any]) -> list[Row]:
    p, t = r["paper"], r["third_order"]
    return [
        make_row(
            "synthesis",
            "synthesis time, third-order box plant vs the paper's plant",
            ("third order", t["median_s"]),
            ("paper", p["median_s"]),
            "s",
            note=f"{t['vertices']} vs {p['vertices']} vertices; first call {r['warmup_s']:.2f} s",
        )
    ]


def _training_rows(r: dict[str, Any]) -> list[Row]:
    ratio_goal = 0.9  # bench_training's stated goal: the shield costs at most 10 % throughput
    sh, un = r["shielded_steps_per_s"], r["unshielded_steps_per_s"]
    return [
        make_row(
            "training",
            "PPO training throughput, shielded vs unshielded",
            ("shielded", sh),
            ("unshielded", un),
            "steps/s",
            goal=f"≥ {ratio_goal}×",
            meets_goal=bool(sh / un >= ratio_goal),
        )
    ]


def generic_rows(suite: str, result: dict[str, Any]) -> list[Row]:
    """Rows in the table's format if the module gives them, else every ratio-like number."""
    given = result.get("rows")
    if (
        isinstance(given, list)
        and given
        and all(isinstance(x, dict) and {"what", "a", "b"} <= set(x) for x in given)
    ):
        return [
            make_row(
                suite,
                str(x["what"]),
                (str(x.get("a_label", "A")), x["a"]),
                (str(x.get("b_label", "B")), x["b"]),
                str(x.get("unit", "")),
                goal=x.get("goal"),
                meets_goal=x.get("meets_goal"),
                note=x.get("note"),
            )
            for x in given
        ]
    rows: list[Row] = []

    def walk(obj: Any, path: str) -> None:
        if isinstance(obj, dict):
            for k, v in obj.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(obj, int | float) and not isinstance(obj, bool):
            if any(w in path.rsplit(".", 1)[-1].lower() for w in ("ratio", "speedup")):
                rows.append(make_row(suite, path, ("A", None), ("B", None), "", ratio=obj))

    walk(result, "")
    return rows


@dataclass(frozen=True)
class Suite:
    """One benchmark: ``module.func(quick=...) -> dict``, turned into rows by ``rows``."""

    name: str
    module: str
    func: str
    description: str
    rows: Callable[[dict[str, Any]], list[Row]] | None = None


_B = "benchmarks."
#: Every suite, in the order they run (cheap ones first; training imports torch).
SUITES: dict[str, Suite] = {
    s.name: s
    for s in (
        Suite("env", _B + "bench_env", "run", "SafeExo-v0 step vs Pendulum-v1 step", _env_rows),
        Suite(
            "shield",
            _B + "bench_shield",
            "run_single",
            "shielded vs unshielded step, single env",
            _shield_rows,
        ),
        Suite(
            "vector",
            _B + "bench_shield",
            "run_vector",
            "vector env and vector shield per env-step, N = 1, 8, 64, 512",
            _vector_rows,
        ),
        Suite(
            "norms",
            _B + "bench_norms",
            "run",
            "composite-norm evaluations vs the cvxpy SDP oracle",
            _norm_rows,
        ),
        Suite(
            "synthesis",
            _B + "bench_synthesis",
            "run",
            "synthesis time, paper plant and third-order plant",
            _synthesis_rows,
        ),
        Suite(
            "training",
            _B + "bench_training",
            "run",
            "PPO training throughput, shielded vs unshielded",
            _training_rows,
        ),
    )
}


def run_suite(suite: Suite, quick: bool) -> dict[str, Any]:
    """Run one suite; never raises for the suite's own failures (they are recorded)."""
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
        entry["rows"] = (suite.rows or (lambda r: generic_rows(suite.name, r)))(result)
    except Exception as exc:  # a changed result shape must not lose the result itself
        entry["table_error"] = f"{type(exc).__name__}: {exc}"
        entry["rows"] = generic_rows(suite.name, result)
    return entry


# -- machine information, files ------------------------------------------------------------------
def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def machine_info() -> dict[str, Any]:
    """Python and library versions, CPU, core count, load and date of this run."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "versions": {
            d: _version(d)
            for d in (
                "numpy",
                "scipy",
                "gymnasium",
                "cvxpy",
                "clarabel",
                "torch",
                "stable-baselines3",
            )
        },
        "numpy": _version("numpy"),
        "nproc": os.cpu_count(),
        "usable_cpus": usable,
        "cpu_model": _cpu_model(),
        "load_average": load,
        "thread_env": {
            k: os.environ.get(k)
            for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
        },
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }


def jsonable(obj: Any) -> Any:
    """``obj`` as strict JSON data: numpy values to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy arrays and scalars
        return jsonable(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    return repr(obj)


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)  # mkstemp's 0600 would hide the report from other users
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _num(v: float | None, unit: str = "") -> str:
    if v is None:
        return "–"
    mag = abs(v)
    s = (
        f"{v:,.0f}"
        if mag >= 100
        else f"{v:.1f}"
        if mag >= 10
        else f"{v:.2f}"
        if mag >= 1
        else f"{v:.3g}"
    )
    return f"{s} {unit}".strip()


def _cell(text: Any) -> str:
    return "" if text is None else str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(report: dict[str, Any]) -> str:
    """The Markdown report: the table of ratios, per-suite status, machine."""
    m = report["machine"]
    load = m["load_average"]
    lines = [
        "# safe-exo benchmarks",
        "",
        f"Command: `{report['command']}` · {m['date']}"
        + (" · quick mode" if report["quick"] else ""),
        "",
        f"> {report['note']}"
        + (f" Load average at start: {load[0]:.2f} on {m['nproc']} CPUs." if load else ""),
        "",
        "| benchmark | measurement | A | B | A / B | goal | note |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in report["table"]:
        goal = r["goal"] or ""
        if r["goal"] and r["meets_goal"] is not None:
            goal += " (met)" if r["meets_goal"] else " (**not met**)"
        a = f"{r['a_label']} {_num(r['a'], r['unit'])}" if r["a"] is not None else "–"
        b = f"{r['b_label']} {_num(r['b'], r['unit'])}" if r["b"] is not None else "–"
        ratio = f"{r['ratio']:.3g}×" if r["ratio"] is not None else "–"
        cells = (r["suite"], r["what"], a, b, ratio, goal, r["note"])
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    lines += ["", "| suite | status | seconds | what |", "|---|---|---|---|"]
    for name, s in report["suites"].items():
        status = s["status"] if s["status"] == "ok" else f"**{s['status']}**: {s['error']}"
        lines.append(
            f"| {name} | {_cell(status)} | {s['seconds']:.1f} | {_cell(s['description'])} |"
        )
    v = m["versions"]
    versions = ", ".join(f"{k} {ver}" for k, ver in v.items() if ver)
    lines += [
        "",
        f"Machine: {m['cpu_model']}, {m['nproc']} CPUs ({m['usable_cpus']} usable), "
        f"{m['platform']}; Python {m['python']}, {versions}.",
        "",
    ]
    return "\n".join(lines)


# -- entry points --------------------------------------------------------------------------------
def run_benchmarks(
    names: Sequence[str] | None, *, quick: bool, out: Path, command: str = "python -m benchmarks"
) -> tuple[dict[str, Any], int]:
    """Run the named suites (all if None) in :data:`SUITES` order and write both files.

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
    for i, name in enumerate(wanted, 1):
        print(f"[{i}/{len(wanted)}] {name}: {SUITES[name].description} ...", file=sys.stderr)
        entry = run_suite(SUITES[name], quick)
        error = f": {entry['error']}" if entry["error"] else ""
        print(f"    {entry['status']} in {entry['seconds']:.1f} s{error}", file=sys.stderr)
        report["table"] += entry.pop("rows")
        report["suites"][name] = entry
    report["total_seconds"] = time.perf_counter() - t0
    report["failed"] = [n for n, s in report["suites"].items() if s["status"] != "ok"]
    report["machine"]["load_average_end"] = machine_info()["load_average"]
    report = jsonable(report)
    out = Path(out)
    write_atomic(out / "benchmarks.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
    write_atomic(out / "benchmarks.md", render_markdown(report))
    return report, 1 if report["failed"] else 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The suite's options, shared by ``python -m benchmarks`` and ``safe-exo bench``."""
    parser.add_argument("--quick", action="store_true", help="short runs (about a minute)")
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"where to write benchmarks.json/.md (default {DEFAULT_OUT})",
    )
    parser.add_argument(
        "--only",
        nargs="+",
        choices=list(SUITES),
        metavar="NAME",
        help=f"run only these suites, of: {', '.join(SUITES)}",
    )


def run_from_args(args: argparse.Namespace) -> int:
    """Handler of both entry points: run, print the table, return the exit status."""
    parts = ["python -m benchmarks"] + (["--quick"] if args.quick else [])
    if args.out != DEFAULT_OUT:
        parts += ["--out", str(args.out)]
    if args.only:
        parts += ["--only", *args.only]
    report, status = run_benchmarks(
        args.only, quick=args.quick, out=args.out, command=" ".join(parts)
    )
    print(render_markdown(report))
    print(f"wrote {Path(args.out) / 'benchmarks.json'} and {Path(args.out) / 'benchmarks.md'}")
    if report["failed"]:
        print(f"failed: {', '.join(report['failed'])}", file=sys.stderr)
    return status


def add_bench_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``bench`` on a subparsers object; its handler (``handler`` and ``func``)
    returns the exit status."""
    p = subparsers.add_parser(
        "bench",
        help="run the benchmark suite, write a JSON and a Markdown table of ratios",
        description=__doc__.splitlines()[0],
    )
    add_arguments(p)
    p.set_defaults(handler=run_from_args, func=run_from_args)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__.splitlines()[0]
    )
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))
