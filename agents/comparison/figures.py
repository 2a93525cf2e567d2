"""What every comparison figure shares: the arms' names in words, one colour, marker and line
style per arm, the caption line, the words on intervals and the cost axis's name
(:mod:`agents.comparison.plots` and :mod:`agents.comparison.curves` draw with them)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from agents.training.arms import ARM_LABELS

#: Colour, marker and line style per arm: no two arms share any of them.
STYLE = {
    "unshielded": ("tab:red", "o", "-"),
    "shielded": ("tab:blue", "s", "--"),
    "penalty": ("tab:orange", "^", (0, (3, 1, 1, 1, 1, 1))),
    "penalty_pid": ("tab:purple", "D", (0, (1, 1))),
    "unshielded_deployed_shielded": ("tab:green", "v", (0, (5, 1, 1, 1))),
    # the default arms get the four named styles
    "ppo_lag": ("tab:brown", "P", ":"),
    "cppo_pid": ("tab:pink", "X", "-."),
    "pi_shielded": ("tab:olive", "*", (0, (5, 2))),
}
#: The cost axis's name: a step's cost counts the constraints it violates.
COST_LABEL = "constraint violations per episode"
#: Ticks an axis aims for (linear axes only).
TICKS = 8


def arm_label(arm: str) -> str:
    """The arm's name in words (the identifier itself for an unknown arm).

    :param arm: an arm of :data:`agents.training.config.ARMS` or
        :data:`agents.training.config.DEPLOY_ARM`.
    """
    return ARM_LABELS.get(arm, arm)


def style(arm: str, i: int) -> tuple[Any, str, Any]:
    """The arm's colour, marker and line style (an unknown arm: by its position).

    :param arm: the arm.
    :param i: its position among the figure's arms.
    """
    return STYLE.get(arm, (f"C{i % 10}", "osD^vP"[i % 6], "-"))


def seeds_text(n: int) -> str:
    """A legend's word on an arm's seeds and interval.

    :param n: the arm's seeds.
    """
    return "1 seed, no interval" if n < 2 else f"{n} seeds, 95% interval"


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


def new_figure(width: float, height: float, text: str) -> Figure:
    """A figure on its own Agg canvas (no pyplot state), with the caption line under it.

    :param width: inches.
    :param height: inches.
    :param text: the caption (:func:`caption`; empty: none).
    """
    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    if text:
        fig.supxlabel(wrap_caption(text, width), fontsize=7, color="0.3")
    return fig


#: Characters of the 7-point caption that fit in one inch of figure width.
CAPTION_CHARS_PER_INCH = 15


def wrap_caption(text: str, width: float) -> str:
    """Break the caption between its `` · `` parts, never inside one, so that each line fits
    a figure ``width`` inches wide.

    :param text: the caption (:func:`caption`).
    :param width: the figure's width in inches.
    :return: the caption with line breaks.
    """
    budget = int(width * CAPTION_CHARS_PER_INCH)
    lines: list[str] = []
    for part in text.split(" · "):
        if lines and len(lines[-1]) + 3 + len(part) <= budget:
            lines[-1] += " · " + part
        else:
            lines.append(part)
    return "\n".join(lines)


def run_configs(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[dict[str, Any]]:
    """Every run's config, with its seed.

    :param runs_by_arm: the runs' results, grouped by training arm.
    """
    return [dict(r["config"], seed=r["seed"]) for runs in runs_by_arm.values() for r in runs]


def run_eval_seeds(runs_by_arm: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[int]:
    """The env seeds of every run's reported evaluation episodes.

    :param runs_by_arm: the runs' results, grouped by training arm.
    """
    return sorted({s for runs in runs_by_arm.values() for r in runs for s in r["eval"]["seeds"]})


def interval_text(counts: Sequence[int]) -> str:
    """The title's word on intervals, for arms of these seed counts.

    :param counts: each arm's seeds.
    """
    if all(n < 2 for n in counts):
        return "1 seed, no interval"
    if all(n >= 2 for n in counts):
        return "mean, 95% interval over seeds"
    return "mean, 95% interval over seeds where an arm has 2 or more"


def cost_limit(configs: Sequence[Mapping[str, Any]]) -> float | None:
    """The cost limit ``d`` of the arms that have one (None: no such arm).

    :param configs: the runs' configs.
    """
    limits = {c.get("cost_limit") for c in configs} - {None}
    return min(limits) if limits else None


def with_legend_row(fig: Figure, columns: int, height: float = 0.22) -> tuple[list[Any], Any]:
    """Data axes in one row over a row of their own for the legend (the caption line goes
    under both), so that a legend hides no data, title or caption.

    :param fig: the figure (:func:`new_figure`).
    :param columns: the data axes, side by side.
    :param height: the legend row's height over the data row's.
    :return: ``(data axes, legend axes)``; :func:`fill_legend` fills the latter.
    """
    grid = fig.add_gridspec(2, columns, height_ratios=[1.0, height])
    axes = [fig.add_subplot(grid[0, j]) for j in range(columns)]
    slot = fig.add_subplot(grid[1, :])
    slot.set_axis_off()
    return axes, slot


def fill_legend(slot: Any, axes: Sequence[Any], ncols: int = 2) -> None:
    """The legend of ``axes``' artists, each label once, in the legend axes ``slot``.

    :param slot: the legend axes of :func:`with_legend_row`.
    :param axes: the data axes whose artists it names, in order.
    :param ncols: columns of the legend.
    """
    handles: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    if handles:
        slot.legend(list(handles.values()), list(handles), loc="center", ncols=ncols, fontsize=7)
