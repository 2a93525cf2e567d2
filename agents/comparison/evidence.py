"""The headline evidence of a comparison from its runs' evaluation episodes: each arm's figures
with their intervals, the anchors of the main table and the arms compared pairwise (the keys
of ``summary.json`` the evidence issue added; the statistics are
:mod:`agents.comparison.headline_stats`').

Every reported run is scored on its seed's own block of evaluation episodes
(:class:`agents.comparison.protocol.Protocol`, nested design, ``shared_episodes=False``): an
arm's figures come from its ``(n_seeds, n_episodes)`` matrix of episode returns and costs, the
intervals are Student's t over seeds of the per-seed means, and two arms are compared on the
seeds they share (hence on the same episodes), cell by cell.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agents.comparison.anchors import PI_ANCHOR
from agents.comparison.headline_stats import arm_figures, pairwise_figures
from agents.training.arms import ARM_LABELS, DEPLOY_ARM

#: The oracle of the loss ratio and of the anchor row.
REFERENCE = "clairvoyant_certified"
#: What the clairvoyant anchor is, said wherever it is shown.
UPPER_BOUND_NOTE = (
    "upper bound: knows the true stiffness and the whole future reference; no causal policy "
    "reaches it"
)

Evaluations = dict[int, Mapping[str, Any]]


def evaluations_by_arm(
    results: Sequence[Mapping[str, Any]], arms: Sequence[str]
) -> dict[str, Evaluations]:
    """The evaluation of each reported arm's run of each seed.

    :param results: the runs' results.
    :param arms: the training arms, in report order (:data:`DEPLOY_ARM` follows
        ``unshielded``).
    :return: ``{arm: {seed: evaluation}}``, arms without runs left out.
    """
    out: dict[str, Evaluations] = {}
    for result in results:
        if result["arm"] not in arms:
            continue
        out.setdefault(result["arm"], {})[int(result["seed"])] = result["eval"]
        if "eval_deployed_shielded" in result:
            out.setdefault(DEPLOY_ARM, {})[int(result["seed"])] = result["eval_deployed_shielded"]
    order = [*arms, DEPLOY_ARM]
    return {a: out[a] for a in order if a in out}


def _matrices(evaluations: Evaluations, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    rows = [evaluations[s]["per_episode"] for s in seeds]
    returns = np.array([[e["task_return"] for e in row] for row in rows], dtype=float)
    costs = np.array([[e["cost"] for e in row] for row in rows], dtype=float)
    return returns, costs


def _reference(
    evaluations: Evaluations, seeds: Sequence[int], oracles: Mapping[str, Any]
) -> np.ndarray | None:
    """The certified optimum on the same episodes, or None if it misses any of them."""
    entry = oracles.get(REFERENCE) or {}
    if entry.get("eval_return_mean") is None or "seeds" not in entry:
        return None
    by_seed = dict(zip(entry["seeds"], entry["per_seed"], strict=True))
    try:
        ref = [[by_seed[int(e)] for e in evaluations[s]["seeds"]] for s in seeds]
    except KeyError:
        return None
    ref_arr = np.array(ref, dtype=float)
    return ref_arr if ref_arr.mean() < 0 else None


def headline(
    evaluations: Mapping[str, Evaluations],
    oracles: Mapping[str, Any],
    anchor: Evaluations | None = None,
) -> dict[str, Any]:
    """Each arm's headline figures, the anchors and the pairwise comparisons.

    :param evaluations: :func:`evaluations_by_arm`.
    :param oracles: the summary's ``oracles`` (per-episode values under ``seeds``/``per_seed``).
    :param anchor: the PI tracker under the shield, ``{seed: evaluation}`` on the same
        episodes (None: not computed).
    :return: ``{"arms": {arm: figures}, "anchors": {...}, "pairwise": {...}}``: figures as
        :func:`agents.comparison.headline_stats.arm_figures` (with ``label``), the anchors
        ``pi_shielded`` (the same figures) and ``clairvoyant_certified`` (its mean return, the
        upper bound), and ``pairwise`` as
        :func:`~agents.comparison.headline_stats.pairwise_figures` plus ``seeds`` per pair.
    """
    rows = dict(evaluations)
    if anchor:
        rows[PI_ANCHOR] = anchor
    figures: dict[str, dict[str, Any]] = {}
    for arm, evals in rows.items():
        seeds = sorted(evals)
        returns, costs = _matrices(evals, seeds)
        ref = _reference(evals, seeds, oracles)
        figures[arm] = {
            "label": ARM_LABELS.get(arm, arm),
            **arm_figures(returns, costs, shared_episodes=False, reference_returns=ref),
        }
    best = (oracles.get(REFERENCE) or {}).get("eval_return_mean")
    anchors: dict[str, Any] = {
        REFERENCE: {
            "label": ARM_LABELS[REFERENCE],
            "eval_return_mean": best,
            "loss_ratio": 1.0 if best is not None else None,
            "note": UPPER_BOUND_NOTE,
        }
    }
    if PI_ANCHOR in figures:
        rates = [ev.get("intervention_rate") for ev in rows[PI_ANCHOR].values()]
        rate = None if None in rates else float(np.mean(rates))
        anchors[PI_ANCHOR] = {**figures.pop(PI_ANCHOR), "mean": {"eval_intervention_rate": rate}}
    pairwise: dict[str, Any] = {}
    for a, b in comparisons(list(rows)):
        seeds = sorted(set(rows[a]) & set(rows[b]))
        if not seeds:
            continue
        matrices = {a: _matrices(rows[a], seeds), b: _matrices(rows[b], seeds)}
        for name, entry in pairwise_figures(matrices, [(a, b)], shared_episodes=False).items():
            pairwise[name] = {"seeds": seeds, **entry}
    return {"arms": figures, "anchors": anchors, "pairwise": pairwise}


def comparisons(arms: Sequence[str]) -> list[tuple[str, str]]:
    """The pairs the summary compares: the shielded arm against every other row (the PI
    anchor included), and the unshielded training deployed with the shield against itself
    without it.

    :param arms: the rows present.
    :return: ``(A, B)`` pairs, each read "A minus B".
    """
    pairs = [("shielded", b) for b in arms if b != "shielded"] if "shielded" in arms else []
    if DEPLOY_ARM in arms and "unshielded" in arms:
        pairs.append((DEPLOY_ARM, "unshielded"))
    return pairs
