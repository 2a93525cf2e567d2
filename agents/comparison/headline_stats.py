"""The headline figures of ``safe-exo compare`` with their intervals: one arm's figures
(:func:`arm_figures`, the per-arm keys of ``summary.json``) and arms compared pairwise
(:func:`pairwise_figures`, ``summary.json["pairwise"]``), on the intervals of
:mod:`agents.comparison.stats` (see its docstring for the two evaluation designs and their
coverage).
One seed gives no interval (``ci95`` None, with the note :data:`agents.comparison.stats.ONE_SEED`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.comparison.stats import (
    ONE_SEED,
    episode_matrix,
    mean_ci,
    probability_of_improvement,
    proportion_ci,
    ratio_ci,
)
from agents.errors import AgentInputError

__all__ = ["arm_figures", "describe_figure", "paired_difference", "pairwise_figures"]


def _interval(lo: float, hi: float, mean: float, method: str) -> dict[str, Any]:
    out: dict[str, Any] = {"mean": float(mean), "ci95": [float(lo), float(hi)], "method": method}
    out["note"] = "zero spread: the interval is the point" if lo == hi else None
    return out


def describe_figure(
    values: np.ndarray, *, shared_episodes: bool, kind: str = "mean", reference: Any = None
) -> dict[str, Any]:
    """One headline figure of one arm: its estimate, 95% interval and method.

    :param values: ``(n_seeds, n_episodes)``.
    :param shared_episodes: the crossed design.
    :param kind: ``"mean"`` (return, cost per episode), ``"proportion"`` (failure rate) or
        ``"ratio"`` (loss ratio, with ``reference`` the denominator).
    :param reference: the ratio's denominator, ``(n_seeds, n_episodes)`` or ``(1, n_episodes)``.
    :return: ``{"mean", "ci95": [lo, hi] or None, "method", "note"}``.
    :raises AgentInputError: for an unknown kind or bad values.
    """
    x = episode_matrix(values, "values")
    design = "seeds x shared episodes" if shared_episodes else "seeds (own episodes)"
    method = {
        "mean": f"Student t, {design}",
        "proportion": f"Korn-Graubard, {design}",
        "ratio": f"delta method + Student t, {design}",
    }.get(kind)
    if method is None:
        raise AgentInputError(f"kind must be 'mean', 'proportion' or 'ratio', got {kind!r}")
    if kind == "ratio" and reference is None:
        raise AgentInputError("kind='ratio' needs a reference (the denominator)")
    if x.shape[0] < 2:
        if kind == "ratio" and np.mean(reference) == 0:
            raise AgentInputError("reference has mean 0: the ratio is undefined")
        mean = x.mean() / np.mean(reference) if kind == "ratio" else x.mean()
        return {"mean": float(mean), "ci95": None, "method": method, "note": ONE_SEED}
    if kind == "mean":
        est = mean_ci(x, shared_episodes=shared_episodes)
    elif kind == "proportion":
        est = proportion_ci(x, shared_episodes=shared_episodes)
    else:
        est = ratio_ci(x, reference, shared_episodes=shared_episodes)
    mean, lo, hi = (float(v) for v in est)
    return _interval(lo, hi, mean, method)


def paired_difference(
    a: np.ndarray, b: np.ndarray, *, shared_episodes: bool, higher_is_better: bool = True
) -> dict[str, Any]:
    """Arm A minus arm B on the same seeds and episodes (cell by cell), with its interval and
    rliable's probability of improvement of A over B on the per-seed means.

    :param a: ``(n_seeds, n_episodes)`` of arm A.
    :param b: the same figure of arm B on the same seeds and episodes.
    :param shared_episodes: the crossed design.
    :param higher_is_better: the figure's direction (False for a cost).
    :return: ``{"mean", "ci95", "method", "note", "probability_of_improvement"}``.
    :raises AgentInputError: for arrays of different shapes.
    """
    a, b = episode_matrix(a, "a"), episode_matrix(b, "b")
    if a.shape != b.shape:
        raise AgentInputError(f"paired arms need the same seeds x episodes: {a.shape} vs {b.shape}")
    out = describe_figure(a - b, shared_episodes=shared_episodes)
    out["method"] = "paired " + out["method"]
    sign = 1.0 if higher_is_better else -1.0
    out["probability_of_improvement"] = probability_of_improvement(
        sign * a.mean(1), sign * b.mean(1)
    )
    return out


def arm_figures(
    returns: np.ndarray,
    costs: np.ndarray,
    *,
    shared_episodes: bool,
    reference_returns: np.ndarray | None = None,
) -> dict[str, Any]:
    """The headline figures of one arm with their intervals: the per-arm keys of
    ``summary.json`` (a failure is an episode of cost > 0).

    :param returns: episode returns, ``(n_seeds, n_episodes)``.
    :param costs: episode costs on the same episodes.
    :param shared_episodes: the crossed design.
    :param reference_returns: the clairvoyant optimum's returns on the same episodes,
        ``(1, n_episodes)`` or ``(n_seeds, n_episodes)`` (None: no loss ratio).
    :return: ``n_seeds``, ``eval_episodes_per_run``, ``eval_return_mean``/``_ci95``,
        ``eval_cost_per_episode_mean``/``_ci95``, ``failure_rate``/``_ci95``, ``loss_ratio``/
        ``_ci95`` (None without a reference), and ``intervals`` (method and note of each).
    :raises AgentInputError: for arrays of different shapes.
    """
    returns, costs = episode_matrix(returns, "returns"), episode_matrix(costs, "costs")
    if returns.shape != costs.shape:
        raise AgentInputError(f"returns {returns.shape} and costs {costs.shape} differ in shape")
    cost = describe_figure(costs, shared_episodes=shared_episodes)
    if cost["ci95"] is not None and cost["ci95"][0] < 0.0:
        # a cost is >= 0, so is its mean: the clipped interval covers whenever the t-interval
        # does (at 2 seeds the t-interval reaches far below 0)
        cost["ci95"][0] = 0.0
        cost["method"] += ", clipped at 0"
    figures = {
        "eval_return": describe_figure(returns, shared_episodes=shared_episodes),
        "eval_cost_per_episode": cost,
        "failure_rate": describe_figure(
            (costs > 0).astype(float), shared_episodes=shared_episodes, kind="proportion"
        ),
    }
    if reference_returns is not None:
        figures["loss_ratio"] = describe_figure(
            returns, shared_episodes=shared_episodes, kind="ratio", reference=reference_returns
        )
    out: dict[str, Any] = {
        "n_seeds": int(returns.shape[0]),
        "eval_episodes_per_run": int(returns.shape[1]),
        "loss_ratio": None,
        "loss_ratio_ci95": None,
    }
    for name, d in figures.items():
        key = name if name in ("failure_rate", "loss_ratio") else f"{name}_mean"
        out[key], out[f"{name}_ci95"] = d["mean"], d["ci95"]
    out["intervals"] = {k: {"method": d["method"], "note": d["note"]} for k, d in figures.items()}
    return out


def pairwise_figures(
    arms: dict[str, tuple[np.ndarray, np.ndarray]],
    pairs: Sequence[tuple[str, str]],
    *,
    shared_episodes: bool,
) -> dict[str, Any]:
    """``summary.json["pairwise"]``: for each pair ``(A, B)``, A − B in return and in cost per
    episode on the same seeds and episodes (:func:`paired_difference`).

    :param arms: ``{arm: (returns, costs)}``, each ``(n_seeds, n_episodes)``, rows and columns
        the same seeds and episodes for every arm.
    :param pairs: the arm pairs to compare.
    :param shared_episodes: the crossed design.
    :return: ``{"A vs B": {"eval_return": {...}, "eval_cost_per_episode": {...}}}``.
    :raises AgentInputError: for an unknown arm.
    """
    out: dict[str, Any] = {}
    for a, b in pairs:
        missing = sorted({a, b} - set(arms))
        if missing:
            raise AgentInputError(f"pairwise: unknown arms {missing}; have {sorted(arms)}")
        (ra, ca), (rb, cb) = arms[a], arms[b]
        out[f"{a} vs {b}"] = {
            "eval_return": paired_difference(ra, rb, shared_episodes=shared_episodes),
            "eval_cost_per_episode": paired_difference(
                ca, cb, shared_episodes=shared_episodes, higher_is_better=False
            ),
        }
    return out
