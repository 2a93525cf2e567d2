"""The tables of a comparison: per-run rows, per-arm totals and mean ± std over seeds, and the
summary files (``summary.json``, ``summary.csv``, ``summary.md``, ``runs.csv``, plots).

``summary.json`` is ``{"arms": {ARM: {...}}, "config": {...}}``; per arm: ``seeds``,
``n_runs``, ``trained_as``, ``evaluated_with_shield``, the :data:`TOTALS` (sums over seeds of
the per-run column without ``_total``), and ``mean``, ``std``, ``per_seed`` of every
:data:`STAT_FIELDS` column. The unshielded training evaluated under the shield is reported as
the arm :data:`~agents.config.DEPLOY_ARM`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.config import DEPLOY_ARM
from agents.io import markdown_table, write_csv
from agents.metrics import mean_std
from agents.plots import write_plots
from shields.fileio import atomic_write_text, write_json

#: The columns of a per-run row (``runs.csv``), in order.
ROW_FIELDS = (
    "arm",
    "seed",
    "train_timesteps",
    "train_cost",
    "train_violating_steps",
    "train_interventions",
    "train_cost_rate",
    "train_intervention_rate",
    "train_failure_rate",
    "train_final_return",
    "eval_episodes",
    "eval_cost",
    "eval_cost_mean",
    "eval_violating_steps",
    "eval_violating_steps_mean",
    "eval_failure_rate",
    "eval_return_mean",
    "eval_tracking_rmse_mean",
    "eval_intervention_rate",
    "train_steps_per_s",
)
#: The columns summarised by mean and std over seeds.
STAT_FIELDS = tuple(f for f in ROW_FIELDS if f not in ("arm", "seed"))
#: Per-arm totals, each the sum over seeds of the per-run column without "_total".
TOTALS = (
    "train_timesteps_total",
    "train_cost_total",
    "train_violating_steps_total",
    "train_interventions_total",
    "eval_episodes_total",
    "eval_cost_total",
    "eval_violating_steps_total",
)
#: Printed columns: (per-run column, label, format of mean and std over seeds).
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


def run_row(result: Mapping[str, Any], *, deployed: bool = False) -> dict[str, Any]:
    """Flatten one run's results into the :data:`ROW_FIELDS` scalars.

    :param result: a run's results (:class:`agents.train.RunOutput` ``.result``).
    :param deployed: use the shielded evaluation of an unshielded run, reported as
        :data:`~agents.config.DEPLOY_ARM` with the same training.
    :return: the row.
    """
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


def rows_by_arm(
    results: Sequence[Mapping[str, Any]], arms: Sequence[str]
) -> dict[str, list[dict[str, Any]]]:
    """Rows grouped by reported arm, in order: requested arms, then :data:`DEPLOY_ARM`.

    :param results: the runs' results.
    :param arms: the training arms, in report order.
    :return: ``{arm: [row per seed, by seed]}``, arms without runs left out.
    """
    order = list(arms) + ([DEPLOY_ARM] if "unshielded" in arms else [])
    grouped: dict[str, list[dict[str, Any]]] = {a: [] for a in order}
    for result in sorted(results, key=lambda r: (r["arm"], r["seed"])):
        if result["arm"] in grouped:
            grouped[result["arm"]].append(run_row(result))
        if result["arm"] == "unshielded" and DEPLOY_ARM in grouped:
            grouped[DEPLOY_ARM].append(run_row(result, deployed=True))
    return {a: rows for a, rows in grouped.items() if rows}


def summarize(results: Sequence[Mapping[str, Any]], arms: Sequence[str]) -> dict[str, Any]:
    """Per-arm totals (summed over seeds) and mean/std over seeds of every per-run scalar.

    :param results: the runs' results.
    :param arms: the training arms, in report order.
    :return: ``{"arms": {ARM: entry}}`` (see the module docstring).
    """
    out: dict[str, Any] = {}
    for arm, rows in rows_by_arm(results, arms).items():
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


def _mean_pm_std(mean: float | None, std: float | None, spec: str) -> str:
    if mean is None:
        return "n/a"
    return f"{mean:{spec}} ± {std:{spec}}"


def format_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Headers and rows (mean ± std over seeds of the :data:`TABLE` columns) of the table.

    :param summary: the output of :func:`summarize`.
    :return: ``(headers, rows)``, one row per arm.
    """
    headers = ["arm", "seeds", *(label for _, label, _ in TABLE)]
    rows = []
    for arm, e in summary["arms"].items():
        cells = [_mean_pm_std(e["mean"][k], e["std"][k], spec) for k, _, spec in TABLE]
        rows.append([arm, str(e["n_runs"]), *cells])
    return headers, rows


def text_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain-text table, columns padded to their widest cell (for the terminal).

    :param headers: the column titles.
    :param rows: the cells, one sequence per row.
    :return: the table with a rule under the headers and a final newline.
    """
    widths = [max(len(str(c)) for c in col) for col in zip(headers, *rows, strict=True)]

    def line(cells: Sequence[Any]) -> str:
        return "  ".join(str(c).ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    lines = [line(headers), line(["-" * w for w in widths]), *(line(r) for r in rows)]
    return "\n".join(lines) + "\n"


def write_summary(
    out: Path, results: Sequence[Mapping[str, Any]], arms: Sequence[str], summary: dict[str, Any]
) -> None:
    """Write ``runs.csv``, ``summary.csv``, ``summary.md``, ``summary.json`` and the plots.

    :param out: the comparison's output directory.
    :param results: the runs' results, in config order.
    :param arms: the training arms, in report order.
    :param summary: :func:`summarize` of ``results`` with its ``config`` entry.
    """
    grouped = rows_by_arm(results, arms)
    write_csv(out / "runs.csv", [r for rows in grouped.values() for r in rows], ROW_FIELDS)
    stat_cols = [f"{f}_{s}" for f in STAT_FIELDS for s in ("mean", "std")]
    summary_rows = [
        {
            "arm": arm,
            "n_runs": e["n_runs"],
            **{t: e[t] for t in TOTALS},
            **{f"{f}_{s}": e[s][f] for f in STAT_FIELDS for s in ("mean", "std")},
        }
        for arm, e in summary["arms"].items()
    ]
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
    runs_of_arm: dict[str, list[Mapping[str, Any]]] = {arm: [] for arm in arms}
    for result in results:
        runs_of_arm[result["arm"]].append(result)
    write_plots(out, runs_of_arm, summary["arms"])
