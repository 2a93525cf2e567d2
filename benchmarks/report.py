"""The report of a benchmark run: machine information and the Markdown table.

The Markdown file holds the table of ratios (each between two figures measured side by side in
the same run), the status of each suite and the machine, with :data:`NOISE_NOTE` on top.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

NOISE_NOTE = (
    "Figures are from a shared, noisy machine (other jobs run beside the benchmark). Each "
    "ratio compares two figures measured side by side in the same run; compare ratios, not "
    "absolute times across runs or machines."
)
#: The libraries whose versions the report records.
VERSIONED = ("numpy", "scipy", "gymnasium", "cvxpy", "clarabel", "torch", "stable-baselines3")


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
    """Python and library versions, CPU, core count, load and date of this run.

    :return: the ``machine`` entry of the report.
    """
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
        "versions": {d: _version(d) for d in VERSIONED},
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
    """The Markdown report: the table of ratios, per-suite status, machine.

    :param report: the JSON report of :func:`benchmarks.runner.run_benchmarks`.
    :return: the Markdown text.
    """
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
