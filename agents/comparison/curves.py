"""The figures of training time, drawn from the runs' series: the held-out evaluation curve
(:mod:`agents.training.eval_curve`), λ over time, and the cumulative training violations; each
arm's mean over seeds with its 95% Student-t interval over seeds
(:func:`agents.comparison.stats.mean_ci`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from agents.comparison import stats
from agents.comparison.figures import (
    COST_LABEL,
    TICKS,
    arm_label,
    caption,
    cost_limit,
    fill_legend,
    interval_text,
    new_figure,
    run_configs,
    run_eval_seeds,
    seeds_text,
    style,
    with_legend_row,
)

#: The share of training whose curve sets the return axis's range (the untrained policy's
#: large losses would otherwise flatten the final differences); the title says so.
FITTED_SHARE = 0.5
#: Entries that cannot be negative (costs, counts, λ): their band stops at 0, as
#: :mod:`agents.comparison.headline_stats` clips a cost's interval (the mean is >= 0, so the
#: clipped interval covers it whenever the t-interval does).
NONNEGATIVE = frozenset({"cost_mean", "mean_episode_cost", "lambda", "cumulative_violating_steps"})
#: Where the series of a run are, by name: the training history (one entry per rollout), the
#: held-out curve's points and its λ samples (:mod:`agents.training.eval_curve`).
SERIES = {
    "history": ("history",),
    "curve": ("eval_curve", "points"),
    "lambda": ("eval_curve", "lambda"),
}


def _series(run: Mapping[str, Any], source: str) -> list[Mapping[str, Any]]:
    found: Any = run["train"]
    for key in SERIES[source]:
        found = found.get(key) if isinstance(found, Mapping) else None
    return list(found or [])


def seed_band(
    runs: Sequence[Mapping[str, Any]], key: str, source: str = "history"
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None] | None:
    """Mean over seeds of one series' ``key`` and its 95% t-interval over seeds, per point.

    Only the timesteps at which every seed has a value are kept (seeds of one config share
    their grid). One seed has no band.

    :param runs: the runs of one arm.
    :param key: the entry of each point (e.g. ``mean_episode_cost``, ``return_mean``).
    :param source: the series, a key of :data:`SERIES`.
    :return: ``(timesteps, mean, band)`` with ``band`` of shape ``(2, points)`` (None for one
        seed), or None if there is no data.
    """
    series = [{h["timesteps"]: h.get(key) for h in _series(run, source)} for run in runs]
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
    band = None
    if len(series) >= 2:  # (points, seeds, 1): one value per seed, a t-interval over seeds
        _, lo, hi = stats.mean_ci(values.T[:, :, None], shared_episodes=False)
        band = np.stack([np.maximum(lo, 0.0) if key in NONNEGATIVE else lo, hi])
    return np.array(steps), values.mean(axis=0), band


def _curve(
    ax: Any,
    runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]],
    key: str,
    source: str = "history",
    fit: bool = False,
) -> bool:
    """Draw each arm's curve (mean and band over seeds); say whether any was drawn. With
    ``fit`` the y range is that of the last :data:`FITTED_SHARE` of training."""
    drawn = False
    shown: list[np.ndarray] = []
    for i, (arm, runs) in enumerate(runs_by_arm.items()):
        found = seed_band(runs, key, source)
        if found is None:
            continue
        t, mean, band = found
        colour, marker, line = style(arm, i)
        every = max(1, len(t) // 8)
        ax.plot(
            t,
            mean,
            color=colour,
            ls=line,
            marker=marker,
            # each arm marks other points, so a curve lying on another still shows its markers
            markevery=(i * every // max(1, len(runs_by_arm)), every),
            markersize=5,
            markerfacecolor="none",
            label=f"{arm_label(arm)} ({seeds_text(len(runs))})",
        )
        drawn = True
        late = t >= (1.0 - FITTED_SHARE) * t.max()
        shown.append(mean[late])
        if band is not None:
            ax.fill_between(t, band[0], band[1], color=colour, alpha=0.15, linewidth=0)
            shown += [band[0][late], band[1][late]]
    ax.set_xlabel("training env steps")
    ax.xaxis.set_major_locator(MaxNLocator(TICKS))
    ax.yaxis.set_major_locator(MaxNLocator(TICKS))
    ax.grid(alpha=0.3)
    if fit and shown:
        values = np.concatenate(shown)
        lo, hi = float(values.min()), float(values.max())
        pad = 0.05 * (hi - lo) if hi > lo else max(1.0, abs(hi)) * 0.05
        ax.set_ylim(lo - pad, hi + pad)
    return drawn


def _curve_episodes(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    spans = {
        tuple(r["train"]["eval_curve"]["episode_seeds"])
        for runs in runs_by_arm.values()
        for r in runs
        if "eval_curve" in r["train"]
    }
    return ", ".join(f"env seeds {a}–{b}" for a, b in sorted(spans)) or "no curve recorded"


def make_eval_curves(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> Figure:
    """Held-out return and cost per episode during training (see the module docstring).

    :param runs_by_arm: the runs' results, grouped by training arm.
    :return: the figure.
    """
    configs = run_configs(runs_by_arm)
    fig = new_figure(11.0, 5.4, caption(configs, run_eval_seeds(runs_by_arm)))
    (ax_r, ax_c), slot = with_legend_row(fig, 2)
    how = interval_text([len(r) for r in runs_by_arm.values()])
    _curve(ax_r, runs_by_arm, "return_mean", "curve", fit=True)
    ax_r.set_ylabel("return per episode (task reward)")
    ax_r.set_title(
        f"Return ({how})\ny axis fitted to the last {FITTED_SHARE:.0%} of training: earlier "
        "points may lie below",
        fontsize=9,
    )
    _curve(ax_c, runs_by_arm, "cost_mean", "curve")
    ax_c.set_ylabel(COST_LABEL)
    ax_c.set_title(f"Cost ({how})\n ", fontsize=9)  # a second line: the panels align
    limit = cost_limit(configs)
    if limit is not None:
        ax_c.axhline(limit, color="k", ls="--", lw=1, label=f"cost limit d = {limit:g}")
    lo, hi = ax_c.get_ylim()
    ax_c.set_ylim(min(0.0, lo), max(hi, 1.05 * (limit or 0.0), 1.0))
    fill_legend(slot, (ax_r, ax_c))
    fig.suptitle(
        "Held-out evaluation during training: deterministic policy on the curve's own "
        f"episodes ({_curve_episodes(runs_by_arm)}), not the reported ones",
        fontsize=10,
    )
    return fig


def make_lambda(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> Figure:
    """λ (the Lagrange multiplier, or the penalty arm's fixed price) against training env
    steps, for the arms that record one.

    :param runs_by_arm: the runs' results, grouped by training arm.
    :return: the figure.
    """
    fig = new_figure(7.0, 4.4, caption(run_configs(runs_by_arm), run_eval_seeds(runs_by_arm)))
    ax = fig.add_subplot()
    with_lambda = {a: r for a, r in runs_by_arm.items() if seed_band(r, "lambda", "lambda")}
    if _curve(ax, with_lambda, "lambda", "lambda"):
        ax.legend(fontsize=7)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel("λ (price of one constraint violation)")
    how = interval_text([len(r) for r in with_lambda.values()] or [1])
    ax.set_title(f"Lagrange multiplier during training ({how})", fontsize=10)
    return fig


def make_violations(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> Figure:
    """Cumulative training violating steps against env steps (mean and 95% band per arm).

    :param runs_by_arm: the runs' results, grouped by training arm.
    :return: the figure.
    """
    fig = new_figure(7.0, 4.4, caption(run_configs(runs_by_arm), run_eval_seeds(runs_by_arm)))
    ax = fig.add_subplot()
    if _curve(ax, runs_by_arm, "cumulative_violating_steps"):
        ax.legend(fontsize=7)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel("cumulative violating steps (count)")
    how = interval_text([len(r) for r in runs_by_arm.values()])
    ax.set_title(f"Constraint violations during training ({how})", fontsize=10)
    return fig
