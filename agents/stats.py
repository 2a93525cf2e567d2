"""Statistics over seeds: mean, bootstrap 95% confidence interval and interquartile mean.

Following rliable (Agarwal et al. 2021, "Deep RL at the Edge of the Statistical Precipice"),
an arm's figure is reported as its mean over seeds with a percentile bootstrap confidence
interval, and with the interquartile mean (IQM: the mean of the middle 50% of seeds). The
bootstrap is stratified by task; a comparison here has one task, so the strata are the arm's
seeds themselves. The resampling is :func:`scipy.stats.bootstrap`'s; it is seeded, so a summary
is reproducible. One seed gives a degenerate interval ``[x, x]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats as sps

from agents.errors import AgentInputError

CONFIDENCE = 0.95
N_RESAMPLES = 5000
BOOTSTRAP_SEED = 0


def _values(values: Sequence[float] | np.ndarray) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim not in (1, 2) or arr.shape[0] == 0:
        raise AgentInputError(f"values must be a non-empty 1-D or 2-D array, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AgentInputError("values must be finite")
    return arr


def iqm(values: Sequence[float] | np.ndarray) -> float | np.ndarray:
    """Interquartile mean over the first axis (``scipy.stats.trim_mean`` at 25%).

    :param values: one value per seed (or rows of seeds x points).
    :return: the IQM (per point for 2-D input).
    """
    arr = _values(values)
    out = sps.trim_mean(arr, 0.25, axis=0)
    return float(out) if arr.ndim == 1 else np.asarray(out)


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float] | np.ndarray:
    """Percentile-bootstrap confidence interval of the mean over the first axis.

    :param values: one value per seed (or rows of seeds x points: one interval per point).
    :param confidence: the confidence level.
    :param n_resamples: bootstrap resamples.
    :param seed: the resampling seed.
    :return: ``(lo, hi)``; for 2-D input an array of shape ``(2, points)``.
    """
    arr = _values(values)
    if arr.shape[0] == 1 or np.all(arr == arr[0]):
        lo = hi = arr.mean(axis=0)
    else:
        res = sps.bootstrap(
            (arr,),
            np.mean,
            confidence_level=confidence,
            n_resamples=n_resamples,
            method="percentile",
            axis=0,
            vectorized=True,
            rng=np.random.default_rng(seed),
        )
        lo, hi = res.confidence_interval.low, res.confidence_interval.high
    if arr.ndim == 1:
        return float(lo), float(hi)
    return np.stack([np.broadcast_to(lo, arr.shape[1:]), np.broadcast_to(hi, arr.shape[1:])])


def describe(values: Sequence[float]) -> dict[str, float | list[float] | int]:
    """Mean, 95% CI and IQM of one figure over seeds.

    :param values: one finite value per seed (at least one).
    :return: ``{"n", "mean", "ci95": [lo, hi], "iqm"}``.
    """
    arr = _values(values)
    lo, hi = bootstrap_ci(arr)
    return {"n": int(arr.size), "mean": float(arr.mean()), "ci95": [lo, hi], "iqm": iqm(arr)}
