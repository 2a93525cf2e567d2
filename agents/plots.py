"""Comparison figures (PNG, matplotlib's Agg canvas, no pyplot state), written atomically.

Every figure has a title, axis labels with units and a legend naming the arms; seeds are
summarised, never drawn as unlabeled lines:

- ``learning_curves.png``: return and cost per training episode against env steps, per arm the
  mean over seeds with its bootstrap 95% band (:mod:`agents.stats`); the cost limit ``d`` of
  the lagrangian arm is drawn;
- ``final_performance.png``: evaluation return against cost per episode, one point per arm
  with its 95% intervals on both axes, the clairvoyant optima and the cost limit drawn;
- ``train_violations.png``: cumulative training violating steps against env steps (mean and
  95% band per arm);
- ``eval_bars.png``: evaluation figures per arm, mean with its 95% interval.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from agents import stats
from agents.io import save_figure

EVAL_BAR_METRICS = (
    ("eval_violating_steps_mean", "violating steps / episode"),
    ("eval_failure_rate", "failure rate (fraction of episodes)"),
    ("eval_return_mean", "return / episode"),
    ("eval_intervention_rate", "intervention rate (fraction of steps)"),
)
_PALETTE = {
    "unshielded": "tab:red",
    "shielded": "tab:blue",
    "penalty": "tab:orange",
    "lagrangian": "tab:purple",
    "unshielded_deployed_shielded": "tab:green",
}
#: Resamples per point of a learning-curve band (a curve has one band per rollout).
CURVE_RESAMPLES = 1000


def _colour(arm: str, i: int) -> Any:
    return _PALETTE.get(arm, f"C{i % 10}")


def _new_figure(width: float = 6.4, height: float = 4.0) -> Figure:
    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def seed_band(
    runs: Sequence[Mapping[str, Any]], key: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Mean over seeds of ``train.history[*][key]`` and its 95% band, per rollout.

    Only the timesteps at which every seed has a value are kept (seeds of one config share
    their rollout grid).

    :param runs: the runs of one arm.
    :param key: the history entry.
    :return: ``(timesteps, mean, band)`` with ``band`` of shape ``(2, points)``, or None.
    """
    series = []
    for run in runs:
        series.append({h["timesteps"]: h.get(key) for h in run["train"]["history"]})
    if not series:
        return None
    steps = sorted(
        t
        for t in set.intersection(*(set(s) for s in series))
        if all(s[t] is not None for s in series)
    )
    if not steps:
        return None
    values = np.array([[s[t] for t in steps] for s in series], dtype=float)
    band = stats.bootstrap_ci(values, n_resamples=CURVE_RESAMPLES)
    return np.array(steps), values.mean(axis=0), np.asarray(band)


def _curve(ax: Any, runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]], key: str) -> bool:
    drawn = False
    for i, (arm, runs) in enumerate(runs_by_arm.items()):
        band = seed_band(runs, key)
        if band is None:
            continue
        t, mean, (lo, hi) = band
        colour = _colour(arm, i)
        ax.plot(t, mean, color=colour, label=f"{arm} (n={len(runs)} seeds)")
        ax.fill_between(t, lo, hi, color=colour, alpha=0.2, linewidth=0)
        drawn = True
    ax.set_xlabel("training env steps")
    ax.grid(alpha=0.3)
    return drawn


def plot_learning_curves(
    runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]],
    path: str | Path,
    cost_limit: float | None = None,
) -> Path:
    """Return and cost per training episode against env steps (see the module docstring).

    :param runs_by_arm: the runs' results, grouped by training arm.
    :param path: the PNG file.
    :param cost_limit: ``d``, drawn on the cost panel (None: not drawn).
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    fig = _new_figure(11.0, 4.2)
    ax_r, ax_c = fig.subplots(1, 2)
    _curve(ax_r, runs_by_arm, "mean_episode_return")
    # symlog: the first episodes' large losses would flatten the final differences of a few units
    ax_r.set_yscale("symlog", linthresh=20.0)
    ax_r.set_ylabel("return per episode (task reward; symlog axis)")
    ax_r.set_title("Training return (last 20 episodes; mean, 95% CI over seeds)", fontsize=9)
    _curve(ax_c, runs_by_arm, "mean_episode_cost")
    ax_c.set_ylabel("cost per episode (violating steps)")
    ax_c.set_title("Training cost (last 20 episodes; mean, 95% CI over seeds)", fontsize=9)
    if cost_limit is not None:
        ax_c.axhline(cost_limit, color="k", ls="--", lw=1, label=f"cost limit d = {cost_limit:g}")
    for ax in (ax_r, ax_c):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle("Learning curves")
    return save_figure(fig, path)


def plot_final_performance(summary: Mapping[str, Any], path: str | Path) -> Path:
    """Evaluation return against cost per episode, one point and 95% CIs per arm.

    :param summary: the comparison summary (``arms``, ``oracles``, ``config``).
    :param path: the PNG file.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    fig = _new_figure(6.4, 4.4)
    ax = fig.add_subplot()
    for i, (arm, e) in enumerate(summary["arms"].items()):
        x, y = e["eval_cost_per_episode_mean"], e["eval_return_mean"]
        if x is None or y is None:
            continue
        xci, yci = e["eval_cost_per_episode_ci95"], e["eval_return_ci95"]
        ax.errorbar(
            x,
            y,
            xerr=[[x - xci[0]], [xci[1] - x]],
            yerr=[[y - yci[0]], [yci[1] - y]],
            fmt="osD^vP"[i % 6],  # distinct markers: points of equal figures stay visible
            markersize=8 - i,
            capsize=4,
            color=_colour(arm, i),
            label=f"{arm} (n={e['n_seeds']})",
        )
    styles = {"clairvoyant": ":", "clairvoyant_certified": "-."}
    for name, style in styles.items():
        value = (summary.get("oracles", {}).get(name) or {}).get("eval_return_mean")
        if value is not None:
            ax.axhline(value, color="grey", ls=style, lw=1, label=f"{name} optimum")
    limit = summary.get("config", {}).get("cost_limit")
    if limit is not None and "lagrangian" in summary["arms"]:
        ax.axvline(limit, color="k", ls="--", lw=1, label=f"cost limit d = {limit:g}")
    ax.set_xlabel("evaluation cost per episode (violating steps)")
    ax.set_ylabel("evaluation return per episode (task reward)")
    ax.set_title("Final performance: mean and 95% CI over seeds", fontsize=10)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def plot_violations(
    runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]], path: str | Path
) -> Path:
    """Cumulative training violating steps against env steps (mean and 95% band per arm).

    :param runs_by_arm: the runs' results, grouped by training arm.
    :param path: the PNG file.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    fig = _new_figure()
    ax = fig.add_subplot()
    if _curve(ax, runs_by_arm, "cumulative_violating_steps"):
        ax.legend(fontsize=7)
    ax.set_ylabel("cumulative violating steps (count)")
    ax.set_title("Constraint violations during training (mean, 95% CI over seeds)", fontsize=10)
    return save_figure(fig, path)


def plot_eval_bars(arms: Mapping[str, Mapping[str, Any]], path: str | Path) -> Path:
    """Bar chart of the evaluation figures per arm (mean and 95% CI over seeds).

    :param arms: the ``arms`` entry of a comparison summary.
    :param path: the PNG file.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    names = list(arms)
    fig = _new_figure(11.0, 3.8)
    axes = fig.subplots(1, len(EVAL_BAR_METRICS))
    colours = [_colour(a, i) for i, a in enumerate(names)]
    for ax, (key, label) in zip(axes, EVAL_BAR_METRICS, strict=True):
        means = np.array([arms[a]["mean"][key] or 0.0 for a in names], dtype=float)
        cis = [arms[a]["ci95"][key] or (m, m) for a, m in zip(names, means, strict=True)]
        err = np.array(
            [
                [m - c[0] for m, c in zip(means, cis, strict=True)],
                [c[1] - m for m, c in zip(means, cis, strict=True)],
            ]
        )
        bars = ax.bar(range(len(names)), means, yerr=np.maximum(err, 0), color=colours, capsize=3)
        ax.set_xticks(range(len(names)), [str(i + 1) for i in range(len(names))])
        ax.set_xlabel("arm (see legend)", fontsize=7)
        ax.set_title(label, fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.legend(
        bars,
        [f"{i + 1}: {a}" for i, a in enumerate(names)],
        loc="outside lower center",
        ncols=min(len(names), 5),
        fontsize=7,
    )
    fig.suptitle("Evaluation (mean and 95% CI over seeds)")
    return save_figure(fig, path)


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
    limit = summary.get("config", {}).get("cost_limit")
    curves = {a: r for a, r in runs_by_arm.items() if r}
    return [
        plot_learning_curves(
            curves, plots / "learning_curves.png", limit if "lagrangian" in curves else None
        ),
        plot_final_performance(summary, plots / "final_performance.png"),
        plot_violations(curves, plots / "train_violations.png"),
        plot_eval_bars(summary["arms"], plots / "eval_bars.png"),
    ]
