"""Comparison figures (PNG, matplotlib's Agg canvas, no pyplot state), written atomically.

- cumulative training violating steps vs timesteps, one colour per arm, one line per seed;
- mean task return of recent training episodes vs timesteps, likewise;
- evaluation bars: mean ± std over seeds of violating steps per episode, failure rate,
  return and intervention rate, per arm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from agents.io import save_figure

EVAL_BAR_METRICS = (
    ("eval_violating_steps_mean", "violating steps / episode"),
    ("eval_failure_rate", "failure rate"),
    ("eval_return_mean", "return"),
    ("eval_intervention_rate", "intervention rate"),
)


def _colours(arms: Sequence[str]) -> dict[str, Any]:
    palette = ("tab:red", "tab:blue", "tab:orange", "tab:purple", "tab:green", "tab:brown")
    return {arm: palette[i % len(palette)] for i, arm in enumerate(arms)}


def _new_figure(width: float = 6.4, height: float = 4.0) -> Figure:
    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_history(
    runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]],
    key: str,
    ylabel: str,
    path: str | Path,
) -> Path:
    """Plot ``train.history[*][key]`` vs timesteps, per arm and seed; skips None points.

    :param runs_by_arm: the runs' results, grouped by arm.
    :param key: the history entry to plot.
    :param ylabel: the y axis label.
    :param path: the PNG file.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    fig = _new_figure()
    ax = fig.add_subplot()
    colours = _colours(list(runs_by_arm))
    for arm, runs in runs_by_arm.items():
        for j, run in enumerate(runs):
            history = run["train"]["history"]
            points = [(h["timesteps"], h[key]) for h in history if h[key] is not None]
            if not points:
                continue
            xs, ys = zip(*points, strict=True)
            ax.plot(xs, ys, color=colours[arm], alpha=0.85, label=arm if j == 0 else None)
    ax.set_xlabel("training timesteps")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if runs_by_arm:
        ax.legend()
    return save_figure(fig, path)


def plot_eval_bars(arms: Mapping[str, Mapping[str, Any]], path: str | Path) -> Path:
    """Bar chart of the evaluation figures in a summary's ``arms`` (mean ± std over seeds).

    :param arms: the ``arms`` entry of a comparison summary.
    :param path: the PNG file.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    names = list(arms)
    colours = _colours(names)
    fig = _new_figure(10.0, 3.6)
    axes = fig.subplots(1, len(EVAL_BAR_METRICS))
    for ax, (key, label) in zip(axes, EVAL_BAR_METRICS, strict=True):
        means = [arms[a]["mean"][key] for a in names]
        stds = [arms[a]["std"][key] for a in names]
        ax.bar(range(len(names)), means, yerr=stds, color=[colours[a] for a in names], capsize=3)
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)


def write_plots(
    out_dir: str | Path,
    runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]],
    summary_arms: Mapping[str, Mapping[str, Any]],
) -> list[Path]:
    """Write the three comparison figures into ``out_dir/plots``.

    :param out_dir: the comparison's output directory.
    :param runs_by_arm: the runs' results, grouped by training arm.
    :param summary_arms: the ``arms`` entry of the comparison summary.
    :return: the paths of the figures.
    """
    plots = Path(out_dir) / "plots"
    return [
        plot_history(
            runs_by_arm,
            "cumulative_violating_steps",
            "cumulative training violating steps",
            plots / "train_violations.png",
        ),
        plot_history(
            runs_by_arm,
            "mean_episode_return",
            "training return (recent episodes)",
            plots / "train_return.png",
        ),
        plot_eval_bars(summary_arms, plots / "eval_bars.png"),
    ]
