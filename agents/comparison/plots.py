"""Comparison figures (PNG, matplotlib's Agg canvas, no pyplot state), written atomically.

Every figure names the arms in words (:data:`ARM_LABELS`), has a title, axis labels with
units, linear axes with enough ticks, and a caption line with the env, the training steps, the
seeds and the evaluation episodes. Each arm has its own colour, marker and line style, so arms
with equal figures stay visible. A band or bar over seeds is the mean with its 95% Student-t
interval over seeds (:func:`agents.comparison.stats.mean_ci`); the final-performance point
carries the summary's headline intervals; an arm with one seed shows its value alone and says
"1 seed, no interval". Cost is ``info["cost"]`` summed over an episode: the constraints
violated in each step (0 to 3), hence "constraint violations per episode".

- ``eval_curves.png``: the held-out evaluation during training
  (:mod:`agents.training.eval_curve`): return and cost per episode of the deterministic policy
  on the fixed curve episodes against training env steps; the cost limit ``d`` is drawn;
- ``lambda.png``: λ against training env steps for the arms that have one (written only then);
- ``final_performance.png``: evaluation return against cost per episode, one point per arm
  with its intervals on both axes, the clairvoyant optima and the cost limit drawn;
- ``train_violations.png``: cumulative training violating steps against env steps;
- ``eval_bars.png``: evaluation figures per arm, mean with its interval, arms named on the x axis.

``make_*`` build a :class:`~matplotlib.figure.Figure`; :func:`write_plots` saves them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from agents.comparison.curves import make_eval_curves, make_lambda, make_violations, seed_band
from agents.comparison.figures import (
    ARM_LABELS,
    COST_LABEL,
    TICKS,
    arm_label,
    caption,
    cost_limit,
    fill_legend,
    interval_text,
    new_figure,
    seeds_text,
    style,
    with_legend_row,
)
from agents.io import save_figure

__all__ = [
    "ARM_LABELS",
    "EVAL_BAR_METRICS",
    "make_eval_bars",
    "make_eval_curves",
    "make_final_performance",
    "make_lambda",
    "make_violations",
    "write_plots",
]

EVAL_BAR_METRICS = (
    ("eval_violating_steps_mean", "violating steps / episode"),
    ("eval_failure_rate", "failure rate (fraction of episodes)"),
    ("eval_return_mean", "return / episode"),
    ("eval_intervention_rate", "intervention rate (fraction of steps)"),
)


def _summary_configs(summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    return list(summary.get("config", {}).get("configs", {}).values())


def make_final_performance(summary: Mapping[str, Any]) -> Figure:
    """Evaluation return against cost per episode, one point per arm with the summary's 95%
    intervals on both axes (``eval_return_ci95``, ``eval_cost_per_episode_ci95``).

    Markers are unfilled and of decreasing size, so arms at the same point stay visible.

    :param summary: the comparison summary (``arms``, ``oracles``, ``config``).
    :return: the figure.
    """
    fig = new_figure(7.5, 6.4, caption(_summary_configs(summary), summary.get("eval_seeds", [])))
    (ax,), slot = with_legend_row(fig, 1, height=0.4)
    arms = summary["arms"]
    for i, (arm, e) in enumerate(arms.items()):
        x, y = e["eval_cost_per_episode_mean"], e["eval_return_mean"]
        if x is None or y is None:
            continue
        colour, marker, _ = style(arm, i)
        xerr = yerr = None
        xci, yci = e.get("eval_cost_per_episode_ci95"), e.get("eval_return_ci95")
        if e["n_seeds"] >= 2 and xci is not None and yci is not None:
            xerr, yerr = [[x - xci[0]], [xci[1] - x]], [[y - yci[0]], [yci[1] - y]]
        ax.errorbar(
            x,
            y,
            xerr=xerr,
            yerr=yerr,
            fmt=marker,
            markersize=14 - 2 * i,
            markerfacecolor="none",
            markeredgewidth=1.6,
            capsize=4,
            color=colour,
            zorder=3 + i,
            label=f"{arm_label(arm)} ({seeds_text(e['n_seeds'])})",
        )
    styles = {"clairvoyant": ":", "clairvoyant_certified": "-."}
    for name, dash in styles.items():
        value = (summary.get("oracles", {}).get(name) or {}).get("eval_return_mean")
        if value is not None:
            words = "clairvoyant optimum" + (", inside Ω_c" if name.endswith("certified") else "")
            words += " (an upper bound: it knows kh and the future reference)"
            ax.axhline(value, color="grey", ls=dash, lw=1, label=words)
    limit = cost_limit(_summary_configs(summary))
    if limit is not None:
        ax.axvline(limit, color="k", ls="--", lw=1, label=f"cost limit d = {limit:g}")
    ax.set_xlabel(f"evaluation cost: {COST_LABEL}")
    ax.set_ylabel("evaluation return per episode (task reward)")
    how = interval_text([e["n_seeds"] for e in arms.values()])
    ax.set_title(f"Final performance ({how})", fontsize=10)
    ax.xaxis.set_major_locator(MaxNLocator(TICKS))
    ax.yaxis.set_major_locator(MaxNLocator(TICKS))
    ax.grid(alpha=0.3)
    fill_legend(slot, [ax], ncols=1)
    return fig


def make_eval_bars(summary: Mapping[str, Any]) -> Figure:
    """Bar chart of the evaluation figures per arm (mean and 95% CI over seeds).

    :param summary: the comparison summary (its ``arms``, ``config`` and ``eval_seeds``).
    :return: the figure.
    """
    arms = summary["arms"]
    names = list(arms)
    fig = new_figure(12.0, 4.8, caption(_summary_configs(summary), summary.get("eval_seeds", [])))
    axes = fig.subplots(1, len(EVAL_BAR_METRICS))
    colours = [style(a, i)[0] for i, a in enumerate(names)]
    hatches = ["", "//", "..", "xx", "\\\\"]
    for ax, (key, label) in zip(axes, EVAL_BAR_METRICS, strict=True):
        means = np.array([arms[a]["mean"][key] or 0.0 for a in names], dtype=float)
        err = np.zeros((2, len(names)))
        for j, a in enumerate(names):
            ci = arms[a]["ci95"][key]
            if arms[a]["n_seeds"] >= 2 and ci is not None:
                err[:, j] = [max(0.0, means[j] - ci[0]), max(0.0, ci[1] - means[j])]
        yerr = err if err.any() else None  # no caps for arms without an interval
        bars = ax.bar(range(len(names)), means, yerr=yerr, color=colours, capsize=3)
        for bar, hatch in zip(bars, hatches * len(names), strict=False):
            bar.set_hatch(hatch)
        ax.set_xticks(range(len(names)), [arm_label(a) for a in names], rotation=35, ha="right")
        ax.tick_params(axis="x", labelsize=6)
        ax.yaxis.set_major_locator(MaxNLocator(6))
        ax.set_title(label, fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    how = interval_text([arms[a]["n_seeds"] for a in names])
    fig.suptitle(f"Evaluation ({how})", fontsize=10)
    return fig


def write_plots(
    out_dir: str | Path,
    runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]],
    summary: Mapping[str, Any],
) -> list[Path]:
    """Write the comparison figures into ``out_dir/plots``.

    :param out_dir: the comparison's output directory.
    :param runs_by_arm: the runs' results, grouped by training arm.
    :param summary: the comparison summary.
    :return: the paths of the figures.
    """
    plots = Path(out_dir) / "plots"
    curves = {a: r for a, r in runs_by_arm.items() if r}
    figures = {"eval_curves.png": make_eval_curves(curves)}
    if any(seed_band(r, "lambda", "lambda") for r in curves.values()):
        figures["lambda.png"] = make_lambda(curves)
    figures["final_performance.png"] = make_final_performance(summary)
    figures["train_violations.png"] = make_violations(curves)
    figures["eval_bars.png"] = make_eval_bars(summary)
    return [save_figure(fig, plots / name) for name, fig in figures.items()]
