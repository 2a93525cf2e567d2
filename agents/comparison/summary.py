"""The tables of a comparison: per-run rows, per-arm totals, statistics over seeds, and the
summary files (``summary.json``, ``summary.csv``, ``summary.md``, ``runs.csv``, plots).

``summary.json`` is ``{"arms": {ARM: {...}}, "eval_seeds": [...], "oracles": {...},
"config": {...}}``. Per arm: ``seeds``, ``n_runs``, ``n_seeds``, ``trained_as``,
``evaluated_with_shield``, the :data:`TOTALS` (sums over seeds of the per-run column without
``_total``); ``mean``, ``std``, ``per_seed``, ``ci95`` (percentile-bootstrap 95% interval of
the mean over seeds, :mod:`agents.comparison.stats`) and ``iqm`` of every :data:`STAT_FIELDS`
column; and
the headline figures ``eval_return_mean``, ``eval_return_ci95``, ``eval_return_iqm``,
``eval_cost_per_episode_mean``, ``eval_cost_per_episode_ci95``, ``eval_cost_per_episode_iqm``
and ``loss_ratio`` (the arm's tracking loss, minus its return, over that of
``oracles["clairvoyant_certified"]``; 1 is the best a certified-safe policy can do).
``oracles`` holds ``{"clairvoyant": {"eval_return_mean"}, "clairvoyant_certified":
{"eval_return_mean"}}`` on the same ``eval_seeds``. The unshielded training evaluated under the
shield is reported as the arm :data:`~agents.training.config.DEPLOY_ARM`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.comparison import stats
from agents.comparison.plots import write_plots
from agents.io import markdown_table, write_csv
from agents.training.config import DEPLOY_ARM
from agents.training.metrics import mean_std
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
    "train_final_cost",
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

    :param result: a run's results (:class:`agents.training.train.RunOutput` ``.result``).
    :param deployed: use the shielded evaluation of an unshielded run, reported as
        :data:`~agents.training.config.DEPLOY_ARM` with the same training.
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
        "train_final_cost": train.get("final_cost_mean"),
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


def summarize(
    results: Sequence[Mapping[str, Any]],
    arms: Sequence[str],
    oracles: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Per-arm totals (summed over seeds) and statistics over seeds of every per-run scalar.

    :param results: the runs' results.
    :param arms: the training arms, in report order.
    :param oracles: the clairvoyant optima on the evaluation seeds (None: not available).
    :return: ``{"arms": {ARM: entry}, "eval_seeds": [...], "oracles": {...}}`` (see the
        module docstring).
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
        entry["n_seeds"] = len(rows)
        entry["mean"], entry["std"], entry["per_seed"] = {}, {}, {}
        entry["ci95"], entry["iqm"] = {}, {}
        for f in STAT_FIELDS:
            values = [r[f] for r in rows]
            entry["per_seed"][f] = values
            finite = [v for v in values if v is not None and math.isfinite(v)]
            m, s = mean_std(finite) if finite else (None, None)
            entry["mean"][f], entry["std"][f] = m, s
            entry["ci95"][f] = list(stats.bootstrap_ci(finite)) if finite else None
            entry["iqm"][f] = stats.iqm(finite) if finite else None
        for name, f in (
            ("eval_return", "eval_return_mean"),
            ("eval_cost_per_episode", "eval_cost_mean"),
        ):
            entry[f"{name}_mean"] = entry["mean"][f]
            entry[f"{name}_ci95"] = entry["ci95"][f]
            entry[f"{name}_iqm"] = entry["iqm"][f]
        entry["loss_ratio"] = loss_ratio(entry["eval_return_mean"], oracles)
        out[arm] = entry
    eval_seeds = sorted({s for r in results for s in r["eval"]["seeds"]})
    return {"arms": out, "eval_seeds": eval_seeds, "oracles": dict(oracles or empty_oracles())}


#: The oracles of ``summary.json``, in order; the loss ratio is to the last (certified) one.
ORACLES = ("clairvoyant", "clairvoyant_certified")


def empty_oracles(note: str = "not computed") -> dict[str, Any]:
    """``oracles`` when the clairvoyant optimum is not available.

    :param note: why.
    :return: every oracle with ``eval_return_mean`` None and the note.
    """
    return {name: {"eval_return_mean": None, "note": note} for name in ORACLES}


def loss_ratio(eval_return: float | None, oracles: Mapping[str, Any] | None) -> float | None:
    """Tracking loss (minus the return) over the certified clairvoyant optimum's.

    :param eval_return: the arm's mean evaluation return.
    :param oracles: the ``oracles`` entry (None: not available).
    :return: the ratio (>= 1 for a certified-safe policy), None if either figure is missing
        or the optimum's loss is not > 0.
    """
    best = ((oracles or {}).get("clairvoyant_certified") or {}).get("eval_return_mean")
    if eval_return is None or best is None or not best < 0:
        return None
    return float(eval_return) / float(best)


def _with_ci(mean: float | None, ci: Sequence[float] | None, spec: str, n_seeds: int) -> str:
    """``mean [lo, hi]``; one seed has no interval, and the cell says so."""
    if mean is None or ci is None:
        return "n/a"
    if n_seeds < 2:
        return f"{mean:{spec}} (1 seed, no interval)"
    return f"{mean:{spec}} [{ci[0]:{spec}}, {ci[1]:{spec}}]"


def _fmt(value: float | None, spec: str) -> str:
    return "n/a" if value is None else f"{value:{spec}}"


#: The headline table: (label, function of an arm's entry).
PAPER_HEADERS = (
    "arm",
    "seeds",
    "return [95% CI]",
    "cost/episode [95% CI]",
    "failure rate",
    "loss ratio",
    "intervention rate",
)


def paper_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The headline table: per arm, return and cost per episode with their 95% CIs over
    seeds, failure rate, loss ratio to the certified clairvoyant optimum and intervention rate
    (all of the evaluation episodes).

    :param summary: the output of :func:`summarize`.
    :return: ``(headers, rows)``, one row per arm.
    """
    rows = []
    for arm, e in summary["arms"].items():
        rows.append(
            [
                arm,
                str(e["n_seeds"]),
                _with_ci(e["eval_return_mean"], e["eval_return_ci95"], ".2f", e["n_seeds"]),
                _with_ci(
                    e["eval_cost_per_episode_mean"],
                    e["eval_cost_per_episode_ci95"],
                    ".1f",
                    e["n_seeds"],
                ),
                _fmt(e["mean"]["eval_failure_rate"], ".2f"),
                _fmt(e["loss_ratio"], ".2f"),
                _fmt(e["mean"]["eval_intervention_rate"], ".3f"),
            ]
        )
    return list(PAPER_HEADERS), rows


def _mean_pm_std(mean: float | None, std: float | None, spec: str, n_seeds: int) -> str:
    if mean is None:
        return "n/a"
    if n_seeds < 2:
        return f"{mean:{spec}} (1 seed)"
    return f"{mean:{spec}} ± {std:{spec}}"


def format_table(summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Headers and rows (mean ± std over seeds of the :data:`TABLE` columns) of the table.

    :param summary: the output of :func:`summarize`.
    :return: ``(headers, rows)``, one row per arm.
    """
    headers = ["arm", "seeds", *(label for _, label, _ in TABLE)]
    rows = []
    for arm, e in summary["arms"].items():
        cells = [_mean_pm_std(e["mean"][k], e["std"][k], spec, e["n_runs"]) for k, _, spec in TABLE]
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


def _summary_markdown(summary: Mapping[str, Any]) -> str:
    config = summary["config"]
    oracles = summary["oracles"]
    lines = ["# safe-exo compare", ""]
    lines.append(
        f"Evaluation: {len(summary['eval_seeds'])} episodes per run on the fixed env seeds "
        f"{summary['eval_seeds'][0]}..{summary['eval_seeds'][-1]}, deterministic policy. Figures "
        "are means over training seeds with a percentile-bootstrap 95% confidence interval "
        "(scipy.stats.bootstrap). Return is the task reward (minus the tracking loss); "
        "cost/episode counts constraint violations (a violating step costs >= 1). The loss "
        "ratio is an arm's tracking loss over the clairvoyant optimum's inside the certified "
        "set Ω_c (1 = the best a certified-safe policy can do)."
    )
    lines.append("")
    headers, rows = paper_table(summary)
    lines.append(markdown_table(headers, rows))
    cells = []
    for name in ORACLES:
        value = oracles.get(name, {}).get("eval_return_mean")
        cells.append(f"{name}: {'n/a' if value is None else f'{value:.2f}'}")
    lines.append("Clairvoyant optima on the same episodes (return): " + "; ".join(cells) + ".")
    if config.get("cost_limit") is not None:
        lines.append(f"Cost limit d of the lagrangian arm: {config['cost_limit']:g} per episode.")
    lines += ["", "## Details (mean ± std over seeds)", ""]
    headers, rows = format_table(summary)
    lines.append(markdown_table(headers, rows))
    return "\n".join(lines)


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
    stat_cols = [
        f"{f}_{s}" for f in STAT_FIELDS for s in ("mean", "std", "ci95_lo", "ci95_hi", "iqm")
    ]
    summary_rows = []
    for arm, e in summary["arms"].items():
        row: dict[str, Any] = {"arm": arm, "n_runs": e["n_runs"], **{t: e[t] for t in TOTALS}}
        for f in STAT_FIELDS:
            ci = e["ci95"][f] or (None, None)
            row.update(
                {
                    f"{f}_mean": e["mean"][f],
                    f"{f}_std": e["std"][f],
                    f"{f}_ci95_lo": ci[0],
                    f"{f}_ci95_hi": ci[1],
                    f"{f}_iqm": e["iqm"][f],
                }
            )
        row["loss_ratio"] = e["loss_ratio"]
        summary_rows.append(row)
    fields = ["arm", "n_runs", *TOTALS, *stat_cols, "loss_ratio"]
    write_csv(out / "summary.csv", summary_rows, fields)
    atomic_write_text(out / "summary.md", _summary_markdown(summary))
    write_json(out / "summary.json", summary)
    runs_of_arm: dict[str, list[Mapping[str, Any]]] = {arm: [] for arm in arms}
    for result in results:
        runs_of_arm[result["arm"]].append(result)
    write_plots(out, runs_of_arm, summary)
