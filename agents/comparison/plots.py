"""Comparison figures (PNG, matplotlib's Agg canvas, no pyplot state), written atomically.

Every figure names the arms in words (:data:`ARM_LABELS`), has a title, axis labels with
units, linear axes with enough ticks, and a caption line with the env, the training steps, the
seeds and the evaluation episodes. Each arm has its own colour, marker and line style, so arms
with equal figures stay visible. Intervals are bootstrap 95% intervals over seeds
(:mod:`agents.comparison.stats`); an arm with one seed shows its value alone and says "1 seed, no
interval":

- ``learning_curves.png``: return and cost per training episode against env steps, per arm the
  mean over seeds with its band; the cost limit ``d`` of the lagrangian arm is drawn;
- ``final_performance.png``: evaluation return against cost per episode, one point per arm
  with its intervals on both axes, the clairvoyant optima and the cost limit drawn;
- ``train_violations.png``: cumulative training violating steps against env steps;
- ``eval_bars.png``: evaluation figures per arm, mean with its interval, arms named on the x axis.

``make_*`` build a :class:`~matplotlib.figure.Figure`; ``plot_*`` save it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from agents.comparison import stats
from agents.io import save_figure

EVAL_BAR_METRICS = (
    ("eval_violating_steps_mean", "violating steps / episode"),
    ("eval_failure_rate", "failure rate (fraction of episodes)"),
    ("eval_return_mean", "return / episode"),
    ("eval_intervention_rate", "intervention rate (fraction of steps)"),
)
#: What each arm is, for a reader who has not seen the code.
ARM_LABELS = {
    "unshielded": "PPO, no shield",
    "shielded": "PPO + shield (training and deployment)",
    "penalty": "PPO + fixed cost penalty",
    "lagrangian": "PPO-Lagrangian",
    "unshielded_deployed_shielded": "PPO trained without, deployed with the shield",
}
#: Colour, marker and line style per arm: no two arms share any of them.
_STYLE = {
    "unshielded": ("tab:red", "o", "-"),
    "shielded": ("tab:blue", "s", "--"),
    "penalty": ("tab:orange", "^", "-."),
    "lagrangian": ("tab:purple", "D", ":"),
    "unshielded_deployed_shielded": ("tab:green", "v", (0, (5, 1, 1, 1))),
}
#: Resamples per point of a learning-curve band (a curve has one band per rollout).
CURVE_RESAMPLES = 1000
#: Ticks an axis aims for (linear axes only).
TICKS = 8
#: The share of training whose curve sets the y range (the first episodes' large losses
#: would otherwise flatten the final differences); the clipped start is said in the label.
FITTED_SHARE = 0.9


def arm_label(arm: str) -> str:
    """The arm's name in words (the identifier itself for an unknown arm).

    :param arm: an arm of :data:`agents.training.config.ARMS` or
        :data:`agents.training.config.DEPLOY_ARM`.
    """
    return ARM_LABELS.get(arm, arm)


def _style(arm: str, i: int) -> tuple[Any, str, Any]:
    return _STYLE.get(arm, (f"C{i % 10}", "osD^vP"[i % 6], "-"))


def _seeds_text(n: int) -> str:
    return "1 seed, no interval" if n < 2 else f"{n} seeds, 95% CI"


def _span(values: Sequence[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:,}" if lo == hi else f"{lo:,}–{hi:,}"


def caption(configs: Sequence[Mapping[str, Any]], eval_seeds: Sequence[int]) -> str:
    """The caption line: env, training steps, seeds and evaluation episodes of the runs.

    :param configs: the runs' configs (:meth:`agents.training.config.RunConfig.to_dict`).
    :param eval_seeds: the env seeds of the evaluation episodes.
    :return: one line, e.g. ``env SafeExo-v0 · 80,000 training env steps per run · ...``.
    """
    if not configs:
        return ""
    envs = sorted({c.get("env_id", "?") for c in configs})
    kwargs = {k: v for c in configs for k, v in (c.get("env_kwargs") or {}).items()}
    env = ", ".join(envs) + (
        f" ({', '.join(f'{k}={v}' for k, v in sorted(kwargs.items()))})" if kwargs else ""
    )
    seeds = sorted({int(c["seed"]) for c in configs})
    parts = [
        f"env {env}",
        f"{_span([int(c['timesteps']) for c in configs])} training env steps per run",
        f"training seeds {', '.join(map(str, seeds))}",
        f"{_span([int(c['eval_episodes']) for c in configs])} evaluation episodes per run"
        + (f" (env seeds {min(eval_seeds)}–{max(eval_seeds)})" if eval_seeds else ""),
    ]
    return " · ".join(parts)


def _new_figure(width: float, height: float, text: str) -> Figure:
    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    if text:
        fig.supxlabel(text, fontsize=7, color="0.3")
    return fig


def seed_band(
    runs: Sequence[Mapping[str, Any]], key: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None] | None:
    """Mean over seeds of ``train.history[*][key]`` and its 95% band, per rollout.

    Only the timesteps at which every seed has a value are kept (seeds of one config share
    their rollout grid). One seed has no band.

    :param runs: the runs of one arm.
    :param key: the history entry.
    :return: ``(timesteps, mean, band)`` with ``band`` of shape ``(2, points)`` (None for one
        seed), or None if there is no data.
    """
    series = [{h["timesteps"]: h.get(key) for h in run["train"]["history"]} for run in runs]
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
    if len(series) >= 2:
        band = np.asarray(stats.bootstrap_ci(values, n_resamples=CURVE_RESAMPLES))
    return np.array(steps), values.mean(axis=0), band


def _curve(ax: Any, runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]], key: str) -> bool:
    """Draw each arm's curve; fit the y range to the last :data:`FITTED_SHARE` of training."""
    shown: list[np.ndarray] = []
    for i, (arm, runs) in enumerate(runs_by_arm.items()):
        found = seed_band(runs, key)
        if found is None:
            continue
        t, mean, band = found
        colour, marker, line = _style(arm, i)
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
            label=f"{arm_label(arm)} ({_seeds_text(len(runs))})",
        )
        late = t >= (1.0 - FITTED_SHARE) * t.max()
        shown.append(mean[late])
        if band is not None:
            ax.fill_between(t, band[0], band[1], color=colour, alpha=0.15, linewidth=0)
            shown += [band[0][late], band[1][late]]
    ax.set_xlabel("training env steps")
    ax.xaxis.set_major_locator(MaxNLocator(TICKS))
    ax.yaxis.set_major_locator(MaxNLocator(TICKS))
    ax.grid(alpha=0.3)
    if shown:
        values = np.concatenate(shown)
        lo, hi = float(values.min()), float(values.max())
        pad = 0.05 * (hi - lo) if hi > lo else max(1.0, abs(hi)) * 0.05
        ax.set_ylim(lo - pad, hi + pad)
    return bool(shown)


def _configs(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[dict[str, Any]]:
    return [dict(r["config"], seed=r["seed"]) for runs in runs_by_arm.values() for r in runs]


def _eval_seeds(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[int]:
    return sorted({s for runs in runs_by_arm.values() for r in runs for s in r["eval"]["seeds"]})


def _interval_text(counts: Sequence[int]) -> str:
    """The title's word on intervals, for arms of these seed counts."""
    if all(n < 2 for n in counts):
        return "1 seed, no interval"
    if all(n >= 2 for n in counts):
        return "mean, 95% CI over seeds"
    return "mean, 95% CI over seeds where an arm has 2 or more"


def make_learning_curves(
    runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]], cost_limit: float | None = None
) -> Figure:
    """Return and cost per training episode against env steps (see the module docstring).

    :param runs_by_arm: the runs' results, grouped by training arm.
    :param cost_limit: ``d``, drawn on the cost panel (None: not drawn).
    :return: the figure.
    """
    fig = _new_figure(11.0, 4.6, caption(_configs(runs_by_arm), _eval_seeds(runs_by_arm)))
    ax_r, ax_c = fig.subplots(1, 2)
    how = _interval_text([len(r) for r in runs_by_arm.values()])
    _curve(ax_r, runs_by_arm, "mean_episode_return")
    ax_r.set_ylabel("return per episode (task reward)")
    ax_r.set_title(f"Training return (last 20 episodes; {how})", fontsize=9)
    _curve(ax_c, runs_by_arm, "mean_episode_cost")
    ax_c.set_ylabel("cost per episode (violating steps)")
    ax_c.set_title(f"Training cost (last 20 episodes; {how})", fontsize=9)
    if cost_limit is not None:
        ax_c.axhline(cost_limit, color="k", ls="--", lw=1, label=f"cost limit d = {cost_limit:g}")
        lo, hi = ax_c.get_ylim()
        ax_c.set_ylim(min(lo, cost_limit), max(hi, cost_limit * 1.05))
    for ax in (ax_r, ax_c):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(
        f"Learning curves (y axes fitted to the last {FITTED_SHARE:.0%} of training)", fontsize=10
    )
    return fig


def _summary_configs(summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    return list(summary.get("config", {}).get("configs", {}).values())


def make_final_performance(summary: Mapping[str, Any]) -> Figure:
    """Evaluation return against cost per episode, one point and 95% CIs per arm.

    Markers are unfilled and of decreasing size, so arms at the same point stay visible.

    :param summary: the comparison summary (``arms``, ``oracles``, ``config``).
    :return: the figure.
    """
    fig = _new_figure(7.0, 4.8, caption(_summary_configs(summary), summary.get("eval_seeds", [])))
    ax = fig.add_subplot()
    arms = summary["arms"]
    for i, (arm, e) in enumerate(arms.items()):
        x, y = e["eval_cost_per_episode_mean"], e["eval_return_mean"]
        if x is None or y is None:
            continue
        colour, marker, _ = _style(arm, i)
        xerr = yerr = None
        if e["n_seeds"] >= 2:
            xci, yci = e["eval_cost_per_episode_ci95"], e["eval_return_ci95"]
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
            label=f"{arm_label(arm)} ({_seeds_text(e['n_seeds'])})",
        )
    styles = {"clairvoyant": ":", "clairvoyant_certified": "-."}
    for name, style in styles.items():
        value = (summary.get("oracles", {}).get(name) or {}).get("eval_return_mean")
        if value is not None:
            words = "clairvoyant optimum" + (", inside Ω_c" if name.endswith("certified") else "")
            ax.axhline(value, color="grey", ls=style, lw=1, label=words)
    limit = summary.get("config", {}).get("cost_limit")
    if limit is not None and "lagrangian" in arms:
        ax.axvline(limit, color="k", ls="--", lw=1, label=f"cost limit d = {limit:g}")
    ax.set_xlabel("evaluation cost per episode (violating steps)")
    ax.set_ylabel("evaluation return per episode (task reward)")
    how = _interval_text([e["n_seeds"] for e in arms.values()])
    ax.set_title(f"Final performance ({how})", fontsize=10)
    ax.xaxis.set_major_locator(MaxNLocator(TICKS))
    ax.yaxis.set_major_locator(MaxNLocator(TICKS))
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    return fig


def make_violations(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> Figure:
    """Cumulative training violating steps against env steps (mean and 95% band per arm).

    :param runs_by_arm: the runs' results, grouped by training arm.
    :return: the figure.
    """
    fig = _new_figure(7.0, 4.4, caption(_configs(runs_by_arm), _eval_seeds(runs_by_arm)))
    ax = fig.add_subplot()
    if _curve(ax, runs_by_arm, "cumulative_violating_steps"):
        ax.legend(fontsize=7)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel("cumulative violating steps (count)")
    how = _interval_text([len(r) for r in runs_by_arm.values()])
    ax.set_title(f"Constraint violations during training ({how})", fontsize=10)
    return fig


def make_eval_bars(summary: Mapping[str, Any]) -> Figure:
    """Bar chart of the evaluation figures per arm (mean and 95% CI over seeds).

    :param summary: the comparison summary (its ``arms``, ``config`` and ``eval_seeds``).
    :return: the figure.
    """
    arms = summary["arms"]
    names = list(arms)
    fig = _new_figure(12.0, 4.8, caption(_summary_configs(summary), summary.get("eval_seeds", [])))
    axes = fig.subplots(1, len(EVAL_BAR_METRICS))
    colours = [_style(a, i)[0] for i, a in enumerate(names)]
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
    how = _interval_text([arms[a]["n_seeds"] for a in names])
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
    limit = summary.get("config", {}).get("cost_limit")
    curves = {a: r for a, r in runs_by_arm.items() if r}
    figures = {
        "learning_curves.png": make_learning_curves(
            curves, limit if "lagrangian" in curves else None
        ),
        "final_performance.png": make_final_performance(summary),
        "train_violations.png": make_violations(curves),
        "eval_bars.png": make_eval_bars(summary),
    }
    return [save_figure(fig, plots / name) for name, fig in figures.items()]
