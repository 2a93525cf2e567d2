"""The summary of a comparison: per-run rows, per-arm totals, statistics over seeds, the
headline evidence, and the summary files (``summary.json``, ``summary.csv``, ``summary.md``,
``runs.csv``, plots).

``summary.json`` is ``{"arms": {ARM: {...}}, "eval_seeds": [...], "oracles": {...},
"anchors": {...}, "pairwise": {...}, "protocol": {...}, "config": {...}}``. Per arm: ``seeds``,
``n_runs``, ``n_seeds``, ``trained_as``, ``evaluated_with_shield``, the :data:`TOTALS` (sums
over seeds of the per-run column without ``_total``); ``mean``, ``std``, ``per_seed``,
``ci95`` (Student-t 95% interval of the mean over seeds) and ``iqm`` of every
:data:`STAT_FIELDS` column; and the headline figures of
:func:`agents.comparison.evidence.headline` on the run's evaluation episodes: ``label``,
``eval_episodes_per_run``, ``eval_return_mean``/``_ci95``, ``eval_cost_per_episode_mean``/
``_ci95`` (cost: constraint violations per step, summed over the episode), ``failure_rate``/
``_ci95``, ``loss_ratio``/``_ci95`` (the arm's tracking loss, minus its return, over that of
``oracles["clairvoyant_certified"]`` on the same episodes: an upper bound that no causal
policy reaches, so no arm reaches 1) and ``intervals`` (each interval's method), with
``eval_return_iqm`` and ``eval_cost_per_episode_iqm``. ``oracles`` holds ``{"clairvoyant":
{"eval_return_mean", "seeds", "per_seed"}, "clairvoyant_certified": {...}}`` on ``eval_seeds``;
``anchors`` the hand-written PI under the shield (``pi_shielded``, the figures of an arm) and
the clairvoyant bound; ``pairwise`` the arms compared on the same seeds and episodes;
``protocol`` the disjoint seed sets (:meth:`agents.comparison.protocol.Protocol.to_dict`). The
unshielded training evaluated under the shield is reported as the arm
:data:`~agents.training.config.DEPLOY_ARM`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.comparison import stats
from agents.comparison.evidence import evaluations_by_arm, headline
from agents.comparison.plots import write_plots
from agents.comparison.tables import TABLE as TABLE
from agents.comparison.tables import format_table as format_table
from agents.comparison.tables import paper_table as paper_table
from agents.comparison.tables import summary_markdown
from agents.comparison.tables import text_table as text_table
from agents.io import write_csv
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
    anchor: Mapping[int, Mapping[str, Any]] | None = None,
    protocol: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Per-arm totals (summed over seeds), statistics over seeds of every per-run scalar, the
    headline figures with their intervals, the anchors and the pairwise comparisons.

    :param results: the runs' results.
    :param arms: the training arms, in report order.
    :param oracles: the clairvoyant optima on the evaluation episodes (None: not available).
    :param anchor: the PI tracker under the shield, ``{seed: evaluation}`` (None: none).
    :param protocol: :meth:`agents.comparison.protocol.Protocol.to_dict` (None: left out).
    :return: ``{"arms": {ARM: entry}, "eval_seeds": [...], "oracles": {...}, "anchors":
        {...}, "pairwise": {...}, "protocol": {...}}`` (see the module docstring).
    """
    oracles = dict(oracles or empty_oracles())
    evidence = headline(evaluations_by_arm(results, arms), oracles, dict(anchor or {}))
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
            entry["ci95"][f] = _t_interval(finite)
            entry["iqm"][f] = stats.iqm(finite) if finite else None
        for name, f in (
            ("eval_return", "eval_return_mean"),
            ("eval_cost_per_episode", "eval_cost_mean"),
        ):
            entry[f"{name}_mean"] = entry["mean"][f]
            entry[f"{name}_ci95"] = entry["ci95"][f]
            entry[f"{name}_iqm"] = entry["iqm"][f]
        entry.update(evidence["arms"][arm])
        out[arm] = entry
    eval_seeds = sorted({s for r in results for s in r["eval"]["seeds"]})
    summary = {"arms": out, "eval_seeds": eval_seeds, "oracles": oracles}
    summary.update(anchors=evidence["anchors"], pairwise=evidence["pairwise"])
    if protocol is not None:
        summary["protocol"] = dict(protocol)
    return summary


def _t_interval(values: Sequence[float]) -> list[float] | None:
    """Student's t 95% interval of the mean over seeds (None for fewer than 2 seeds)."""
    if len(values) < 2:
        return None
    _, lo, hi = stats.mean_ci(np.asarray(values, dtype=float)[:, None], shared_episodes=False)
    return [float(lo), float(hi)]


#: The oracles of ``summary.json``, in order; the loss ratio is to the last (certified) one.
ORACLES = ("clairvoyant", "clairvoyant_certified")
#: The headline figures of an arm in ``summary.csv`` (an interval as ``_lo`` and ``_hi``).
HEADLINE_CSV = (
    "eval_episodes_per_run",
    "eval_return_mean",
    "eval_return_ci95",
    "eval_cost_per_episode_mean",
    "eval_cost_per_episode_ci95",
    "failure_rate",
    "failure_rate_ci95",
    "loss_ratio",
    "loss_ratio_ci95",
)


def empty_oracles(note: str = "not computed") -> dict[str, Any]:
    """``oracles`` when the clairvoyant optimum is not available.

    :param note: why.
    :return: every oracle with ``eval_return_mean`` None and the note.
    """
    return {name: {"eval_return_mean": None, "note": note} for name in ORACLES}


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
        row["label"] = e.get("label", arm)
        for key in HEADLINE_CSV:
            value = e.get(key)
            if key.endswith("_ci95"):
                row[f"{key}_lo"], row[f"{key}_hi"] = value or (None, None)
            else:
                row[key] = value
        summary_rows.append(row)
    for name, entry in summary.get("anchors", {}).items():
        anchor = {"arm": name, "label": entry.get("label", name)}
        anchor.update({k: entry.get(k) for k in HEADLINE_CSV if not k.endswith("_ci95")})
        for key in (k for k in HEADLINE_CSV if k.endswith("_ci95")):
            anchor[f"{key}_lo"], anchor[f"{key}_hi"] = entry.get(key) or (None, None)
        summary_rows.append(anchor)
    headline_cols = [
        c for k in HEADLINE_CSV for c in ((f"{k}_lo", f"{k}_hi") if k.endswith("_ci95") else (k,))
    ]
    fields = ["arm", "label", "n_runs", *TOTALS, *stat_cols, *headline_cols]
    write_csv(out / "summary.csv", summary_rows, fields)
    atomic_write_text(out / "summary.md", summary_markdown(summary))
    write_json(out / "summary.json", summary)
    runs_of_arm: dict[str, list[Mapping[str, Any]]] = {arm: [] for arm in arms}
    for result in results:
        runs_of_arm[result["arm"]].append(result)
    write_plots(out, runs_of_arm, summary)
