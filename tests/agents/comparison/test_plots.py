"""The comparison figures, rendered from a small fake summary and fake runs and read back
through matplotlib's objects (titles, legends, labels, ticks, markers, band vertices), not
pixels."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.lines import Line2D
from scipy import stats as sps

from agents.comparison.plots import (
    ARM_LABELS,
    EVAL_BAR_METRICS,
    make_eval_bars,
    make_eval_curves,
    make_final_performance,
    make_lambda,
    make_violations,
    write_plots,
)

ARMS = ("unshielded", "shielded", "ppo_lag", "unshielded_deployed_shielded")
STEPS = [2048 * k for k in range(1, 21)]


CURVE_STEPS = [0, 12_288, 24_576, 36_864, 40_960]


def run(arm: str, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    history = [
        {
            "timesteps": t,
            "mean_episode_return": -500.0 / (k + 1) - 5 + rng.normal(0, 0.1),
            "mean_episode_cost": (0.0 if arm == "shielded" else 40.0 / (k + 1)),
            "cumulative_violating_steps": 0 if arm == "shielded" else 10 * k,
        }
        for k, t in enumerate(STEPS)
    ]
    points = [
        {
            "timesteps": t,
            "return_mean": -300.0 / (k + 1) - 5 + rng.normal(0, 0.2),
            "cost_mean": 0.0 if arm == "shielded" else 30.0 / (k + 1) + rng.uniform(0, 2),
        }
        for k, t in enumerate(CURVE_STEPS)
    ]
    curve: dict[str, Any] = {"episode_seeds": [30_000, 30_015], "points": points, "lambda": []}
    if arm == "ppo_lag":
        curve["lambda"] = [
            {"timesteps": t, "lambda": 0.5 * k + rng.uniform(0, 0.2)} for k, t in enumerate(STEPS)
        ]
    config = {"env_id": "SafeExo-v0", "env_kwargs": {}, "timesteps": STEPS[-1], "eval_episodes": 5}
    config["cost_limit"] = 25.0 if arm == "ppo_lag" else None
    return {
        "arm": arm,
        "seed": seed,
        "config": dict(config, arm=arm, seed=seed),
        "train": {"history": history, "eval_curve": curve},
        "eval": {"seeds": [10_000 + i for i in range(5)]},
    }


def summary(n_seeds: int) -> dict[str, Any]:
    def entry(ret: float, cost: float) -> dict[str, Any]:
        spread = 0.0 if n_seeds == 1 else 0.5
        figures = {
            "eval_violating_steps_mean": cost,
            "eval_failure_rate": 0.1,
            "eval_return_mean": ret,
            "eval_intervention_rate": 0.01,
            "eval_cost_mean": cost,
        }
        return {
            "n_seeds": n_seeds,
            "n_runs": n_seeds,
            "eval_return_mean": ret,
            "eval_return_ci95": [ret - spread, ret + spread],
            "eval_cost_per_episode_mean": cost,
            "eval_cost_per_episode_ci95": [cost - spread, cost + spread],
            "mean": figures,
            "std": dict.fromkeys(figures, spread),
            "ci95": {k: [v - spread, v + spread] for k, v in figures.items()},
            "loss_ratio": 1.2,
        }

    seeds = range(n_seeds)
    return {
        # shielded and deployed-shielded at the same point: both must stay visible
        "arms": {
            "unshielded": entry(-9.45, 20.0),
            "shielded": entry(-6.0, 0.0),
            "ppo_lag": entry(-7.0, 24.0),
            "unshielded_deployed_shielded": entry(-6.0, 0.0),
        },
        "oracles": {"clairvoyant_certified": {"eval_return_mean": -5.0}},
        "eval_seeds": [10_000 + i for i in range(5)],
        "config": {
            "cost_limit": 25.0,
            "configs": {f"{a}-seed{s}": run(a, s)["config"] for a in ARMS[:3] for s in seeds},
        },
    }


def runs_by_arm(n_seeds: int) -> dict[str, list[dict[str, Any]]]:
    return {a: [run(a, s) for s in range(n_seeds)] for a in ARMS[:3]}


def legend_texts(ax: Any) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def data_axes(fig: Any) -> list[Any]:
    return [ax for ax in fig.axes if ax.axison]


def figure_legend(fig: Any) -> list[str]:
    """The one legend, in a row of its own under the data axes (which carry none)."""
    (slot,) = [ax for ax in fig.axes if not ax.axison]
    data = data_axes(fig)
    assert all(ax.get_legend() is None for ax in data)
    assert slot.get_position().y1 <= min(ax.get_position().y0 for ax in data)
    return [t.get_text() for t in slot.get_legend().get_texts()]


def check_caption(fig: Any, n_seeds: int) -> None:
    from agents.comparison.figures import CAPTION_CHARS_PER_INCH

    text = fig.get_supxlabel()
    budget = fig.get_figwidth() * CAPTION_CHARS_PER_INCH
    assert all(len(line) <= budget or " · " not in line for line in text.splitlines())
    assert "env SafeExo-v0" in text and f"{STEPS[-1]:,} training env steps per run" in text
    assert f"training seeds {', '.join(map(str, range(n_seeds)))}" in text
    assert "5 evaluation episodes per run (env seeds 10000–10004)" in text


def visible_ticks(axis: Any, lo: float, hi: float) -> int:
    return sum(lo <= t <= hi for t in axis.get_ticklocs())


def t_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 95% Student-t interval over seeds (rows), per point, computed here by hand."""
    n = values.shape[0]
    half = sps.t.ppf(0.975, n - 1) * values.std(axis=0, ddof=1) / np.sqrt(n)
    return values.mean(axis=0) - half, values.mean(axis=0) + half


def band_limits(collection: Any, t: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The lower and upper edges of a fill_between band at the timesteps ``t``."""
    vertices = collection.get_paths()[0].vertices
    lo = [vertices[np.isclose(vertices[:, 0], x), 1].min() for x in t]
    hi = [vertices[np.isclose(vertices[:, 0], x), 1].max() for x in t]
    return np.array(lo), np.array(hi)


@pytest.mark.parametrize("n_seeds", [1, 3])
def test_eval_curves_show_held_out_return_and_cost_with_t_bands(n_seeds: int) -> None:
    runs = runs_by_arm(n_seeds)
    fig = make_eval_curves(runs)
    ax_r, ax_c = data_axes(fig)
    check_caption(fig, n_seeds)
    assert "30000–30015" in fig.get_suptitle() and "not the reported" in fig.get_suptitle()
    assert ax_c.get_ylabel() == "constraint violations per episode"
    assert ax_r.get_ylabel() == "return per episode (task reward)"
    for ax in (ax_r, ax_c):
        assert ax.get_yscale() == ax.get_xscale() == "linear"
        assert ax.get_xlabel() == "training env steps"
        assert visible_ticks(ax.yaxis, *ax.get_ylim()) >= 4
        assert ("1 seed, no interval" in ax.get_title()) == (n_seeds == 1)
    words = f"({'1 seed, no interval' if n_seeds == 1 else f'{n_seeds} seeds, 95% interval'})"
    names = [f"{ARM_LABELS[a]} {words}" for a in ARMS[:3]]
    assert figure_legend(fig) == [*names, "cost limit d = 25"]  # each label once
    curves = [line for line in ax_r.get_lines() if line.get_label() in names]
    assert [c.get_xdata().tolist() for c in curves] == [CURVE_STEPS] * 3
    # no two arms share a marker or a line style, so equal curves stay distinguishable
    assert len({c.get_marker() for c in curves}) == 3
    assert len({str(c.get_linestyle()) for c in curves}) == 3
    shielded_cost = [
        c for c in ax_c.get_lines() if c.get_label().startswith(ARM_LABELS["shielded"])
    ]
    assert shielded_cost[0].get_ydata().tolist() == [0.0] * len(CURVE_STEPS)
    assert ax_c.get_ylim()[0] <= 0.0
    # the return axis is fitted to the second half of training (from step 20480: about -105
    # and up); the first points (-305, -155) lie below it, and the title says so
    assert -155 < ax_r.get_ylim()[
        0
    ] < -105 and "earlier points may lie below" in ax_r.get_title().replace("\n", " ")
    assert len(ax_r.collections) == (0 if n_seeds == 1 else 3)  # no degenerate band
    if n_seeds > 1:
        values = np.array(
            [
                [p["return_mean"] for p in r["train"]["eval_curve"]["points"]]
                for r in runs["unshielded"]
            ]
        )
        lo, hi = band_limits(ax_r.collections[0], CURVE_STEPS)
        want_lo, want_hi = t_band(values)
        assert lo == pytest.approx(want_lo) and hi == pytest.approx(want_hi)
        assert np.all(hi - lo > 0)


def test_lambda_is_drawn_for_the_arms_that_have_one() -> None:
    runs = runs_by_arm(3)
    fig = make_lambda(runs)
    (ax,) = fig.axes
    assert legend_texts(ax) == [f"{ARM_LABELS['ppo_lag']} (3 seeds, 95% interval)"]
    (line,) = [c for c in ax.get_lines() if c.get_label() in legend_texts(ax)]
    values = np.array(
        [[s["lambda"] for s in r["train"]["eval_curve"]["lambda"]] for r in runs["ppo_lag"]]
    )
    assert line.get_xdata().tolist() == STEPS
    assert line.get_ydata() == pytest.approx(values.mean(axis=0))
    assert ax.get_ylabel().startswith("λ") and ax.get_ylim()[0] == 0.0
    assert ax.get_yscale() == "linear"


@pytest.mark.parametrize("n_seeds", [1, 3])
def test_final_performance_keeps_equal_points_visible(n_seeds: int) -> None:
    fig = make_final_performance(summary(n_seeds))
    (ax,) = data_axes(fig)
    check_caption(fig, n_seeds)
    texts = figure_legend(fig)
    for arm in ARMS:
        assert any(t.startswith(ARM_LABELS[arm]) for t in texts)
    assert not any(arm in t for arm in ARMS for t in texts)  # no code identifiers
    points = [
        line for line in ax.get_lines() if isinstance(line, Line2D) and len(line.get_xdata()) == 1
    ]
    at_origin = [p for p in points if p.get_xdata()[0] == 0.0 and p.get_ydata()[0] == -6.0]
    assert len(at_origin) == 2
    first, second = at_origin
    assert first.get_marker() != second.get_marker()
    assert first.get_markersize() != second.get_markersize()
    assert all(p.get_markerfacecolor() == "none" for p in at_origin)
    assert ("1 seed, no interval" in ax.get_title()) == (n_seeds == 1)
    caps = [c for c in ax.collections if c.get_segments()]  # error bars
    assert (len(caps) == 0) == (n_seeds == 1)
    assert ax.get_xscale() == ax.get_yscale() == "linear"
    assert visible_ticks(ax.yaxis, *ax.get_ylim()) >= 4
    assert ax.get_xlabel() == "evaluation cost: constraint violations per episode"
    assert "cost limit d = 25" in texts
    assert any("upper bound" in t for t in texts)  # the clairvoyant optimum is no causal policy
    if n_seeds > 1:  # the summary's intervals on both axes, as given
        (lag,) = [c for c in ax.containers if c.get_label().startswith(ARM_LABELS["ppo_lag"])]
        _, caps, (xbar, ybar) = lag.lines[0], lag.lines[1], lag.lines[2]
        assert xbar.get_segments()[0][:, 0].tolist() == [23.5, 24.5]
        assert ybar.get_segments()[0][:, 1].tolist() == [-7.5, -6.5]


def test_eval_bars_label_the_x_axis_with_arm_names() -> None:
    fig = make_eval_bars(summary(2))
    assert len(fig.axes) == len(EVAL_BAR_METRICS)
    for ax, (_, label) in zip(fig.axes, EVAL_BAR_METRICS, strict=True):
        assert [t.get_text() for t in ax.get_xticklabels()] == [ARM_LABELS[a] for a in ARMS]
        assert ax.get_title() == label
    check_caption(fig, 2)


def test_violations_caption_and_one_seed_title() -> None:
    fig = make_violations(runs_by_arm(1))
    (ax,) = fig.axes
    assert "1 seed, no interval" in ax.get_title()
    assert ax.get_ylim()[0] == 0.0 and ax.get_ylabel() == "cumulative violating steps (count)"
    check_caption(fig, 1)


def test_write_plots_writes_the_figures(tmp_path) -> None:
    paths = write_plots(tmp_path, runs_by_arm(2), summary(2))
    assert [p.name for p in paths] == [
        "eval_curves.png",
        "lambda.png",
        "final_performance.png",
        "train_violations.png",
        "eval_bars.png",
    ]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    without = {a: r for a, r in runs_by_arm(2).items() if a != "ppo_lag"}
    names = [p.name for p in write_plots(tmp_path / "b", without, summary(2))]
    assert "lambda.png" not in names  # no arm with a multiplier: no empty figure


@given(
    st.lists(st.text("abc ,", min_size=1, max_size=40).filter(lambda t: "·" not in t), max_size=8),
    st.floats(2.0, 14.0),
)
def test_the_caption_breaks_only_between_its_parts_and_each_line_fits(parts, width) -> None:
    from agents.comparison.figures import CAPTION_CHARS_PER_INCH, wrap_caption

    text = " · ".join(parts)
    wrapped = wrap_caption(text, width)
    assert wrapped.replace("\n", " · ") == text
    for line in wrapped.splitlines():  # a line over the budget is one part that alone is
        assert len(line) <= width * CAPTION_CHARS_PER_INCH or " · " not in line
