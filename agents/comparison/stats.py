"""Statistics over seeds and evaluation episodes: the headline intervals, paired comparisons,
and the percentile bootstrap of the learning-curve bands.

**Headline intervals** (return, cost per episode, failure rate, loss ratio, paired differences)
take a ``(n_seeds, n_episodes)`` matrix per arm, one row per training seed, and treat seeds and
evaluation episodes both as random draws (the target is the expectation over training seeds
and over the task's episode distribution). Two evaluation designs:

- ``shared_episodes=False`` (nested): each seed has its own i.i.d. block of episodes. The
  per-seed means are i.i.d., and the interval is Student's t over them (``n_seeds − 1`` df).
- ``shared_episodes=True`` (crossed): every seed runs the same episodes. The variance of the
  grand mean is the two-way random-effects one, ``(MS_seed + MS_episode − MS_residual) /
  (n_seeds·n_episodes)``, with Satterthwaite's degrees of freedom.

A proportion (failure rate) uses Korn & Graubard's (1998) Clopper–Pearson interval at the
design's effective sample size ``p(1 − p)/Var(p̂)`` (at most the number of episodes), so that
0 failures gives a one-sided upper bound, not ``[0, 0]``. A ratio of means (loss ratio) and a
paired difference go through the same variance on their linearisation (delta method) and on
the per-cell differences. Coverage at 10 seeds × 100 episodes is checked by simulation in
``tests/agents/test_stats.py`` (>= 93% at 95%), with the limits measured there: the crossed
design under-covers when episodes are heavy-tailed (lognormal σ = 1.5: ~85%), the nested one
holds (~93%), so the nested design is the one to report. A rare failure rate (2%) on shared
episodes that fail for every seed alike covers ~92.5% (about 2 failing episodes in 100 carry
all the information); no interval at 10 seeds covers a failure rate that differs by orders of
magnitude between seeds (Beta(0.1, 1.9) across seeds: ~82%). One seed gives no interval
(``None``, with a note), never a degenerate one.

**Learning-curve bands** (:func:`bootstrap_ci`, :func:`describe`): following rliable (Agarwal
et al. 2021, "Deep RL at the Edge of the Statistical Precipice"), a curve's point is its mean
over seeds with a percentile bootstrap interval (:func:`scipy.stats.bootstrap`, seeded), and
the interquartile mean (IQM: the mean of the middle 50% of seeds). At 5 seeds that bootstrap
covers ~84% (it is a band for the eye, not a headline interval). One seed gives ``[x, x]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats as sps

from agents.errors import AgentInputError

CONFIDENCE = 0.95
#: The note of a figure measured on one seed.
ONE_SEED = "one seed: no interval"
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


def episode_matrix(values: Sequence[Sequence[float]] | np.ndarray, name: str) -> np.ndarray:
    """A finite ``(..., n_seeds, n_episodes)`` array.

    :param values: the values (one row per seed, one column per episode).
    :param name: the parameter's name, for the error.
    :return: the values as floats.
    :raises AgentInputError: for fewer than 2 axes, an empty axis or a non-finite value.
    """
    arr = np.asarray(values, dtype=float)
    if arr.ndim < 2 or arr.shape[-1] == 0 or arr.shape[-2] == 0:
        raise AgentInputError(
            f"{name} must be a (n_seeds, n_episodes) array (leading batch axes allowed), got "
            f"shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise AgentInputError(f"{name} must be finite")
    return arr


def mean_var_df(
    values: np.ndarray, *, shared_episodes: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grand mean, the variance of that mean and its degrees of freedom (see the module
    docstring for the two designs), over the last two axes.

    :param values: ``(..., n_seeds, n_episodes)``, ``n_seeds >= 2``.
    :param shared_episodes: every seed ran the same episodes (crossed design).
    :return: ``(mean, variance of the mean, df)``, each of the batch shape.
    :raises AgentInputError: for fewer than 2 seeds or non-finite values.
    """
    x = episode_matrix(values, "values")
    n_s, n_e = x.shape[-2:]
    if n_s < 2:
        raise AgentInputError(f"an interval needs >= 2 seeds, got {n_s} ({ONE_SEED})")
    grand = x.mean(axis=(-2, -1))
    rows = x.mean(axis=-1)
    # exact zero for constant data (rounding in the means would leave ~1e-30)
    spread = ~np.all(x == x[..., :1, :1], axis=(-2, -1))
    if not shared_episodes or n_e == 1:
        var = np.where(spread, rows.var(axis=-1, ddof=1) / n_s, 0.0)
        return grand, var, np.full_like(grand, n_s - 1.0)
    cols = x.mean(axis=-2)
    g = grand[..., None]
    ms_seed = n_e * ((rows - g) ** 2).sum(axis=-1) / (n_s - 1)
    ms_episode = n_s * ((cols - g) ** 2).sum(axis=-1) / (n_e - 1)
    resid = x - rows[..., :, None] - cols[..., None, :] + grand[..., None, None]
    ms_resid = (resid**2).sum(axis=(-2, -1)) / ((n_s - 1) * (n_e - 1))
    total = np.maximum(ms_seed + ms_episode - ms_resid, 0.0)
    denom = (
        ms_seed**2 / (n_s - 1) + ms_episode**2 / (n_e - 1) + ms_resid**2 / ((n_s - 1) * (n_e - 1))
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        df = np.where(denom > 0, total**2 / np.where(denom > 0, denom, 1.0), n_s - 1.0)
    return grand, np.where(spread, total / (n_s * n_e), 0.0), np.maximum(df, 1.0)


def mean_ci(
    values: np.ndarray, *, shared_episodes: bool, confidence: float = CONFIDENCE
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and t-interval of a figure over seeds × episodes (batched over leading axes).

    :param values: ``(..., n_seeds, n_episodes)``, ``n_seeds >= 2``.
    :param shared_episodes: the crossed design (see the module docstring).
    :param confidence: the confidence level.
    :return: ``(mean, lo, hi)``; zero spread gives ``lo = hi = mean``.
    :raises AgentInputError: for fewer than 2 seeds or non-finite values.
    """
    mean, var, df = mean_var_df(values, shared_episodes=shared_episodes)
    half = sps.t.ppf(0.5 + confidence / 2, df) * np.sqrt(var)
    return mean, mean - half, mean + half


def proportion_ci(
    indicators: np.ndarray, *, shared_episodes: bool, confidence: float = CONFIDENCE
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rate and Korn–Graubard interval of a 0/1 figure per episode (e.g. "the episode
    violated a constraint"), batched over leading axes.

    :param indicators: ``(..., n_seeds, n_episodes)`` of 0 and 1, ``n_seeds >= 2``.
    :param shared_episodes: the crossed design.
    :param confidence: the confidence level.
    :return: ``(rate, lo, hi)`` inside ``[0, 1]``.
    :raises AgentInputError: for values other than 0 and 1, or fewer than 2 seeds.
    """
    x = episode_matrix(indicators, "indicators")
    if not np.all((x == 0) | (x == 1)):
        raise AgentInputError("indicators must be 0 or 1")
    rate, var, df = mean_var_df(x, shared_episodes=shared_episodes)
    n = x.shape[-2] * x.shape[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        n_eff = np.where(var > 0, rate * (1 - rate) / np.where(var > 0, var, 1.0), n)
    n_eff = np.clip(n_eff, 1.0, n)
    alpha = 1 - confidence
    ratio = sps.norm.ppf(1 - alpha / 2) / sps.t.ppf(1 - alpha / 2, df)
    n_star = n_eff * ratio**2
    events = rate * n_star
    lo = np.where(events > 0, sps.beta.ppf(alpha / 2, events, n_star - events + 1), 0.0)
    hi = np.where(events < n_star, sps.beta.ppf(1 - alpha / 2, events + 1, n_star - events), 1.0)
    return rate, np.nan_to_num(lo, nan=0.0), np.nan_to_num(hi, nan=1.0)


def ratio_ci(
    numerator: np.ndarray,
    denominator: np.ndarray,
    *,
    shared_episodes: bool,
    confidence: float = CONFIDENCE,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ratio of means ``Σ numerator / Σ denominator`` and its delta-method t-interval (the
    mean of ``(numerator − R·denominator) / mean(denominator)`` through :func:`mean_var_df`).

    For the loss ratio: an arm's returns over the clairvoyant optimum's on the same episodes
    (both negative: the ratio of the losses).

    :param numerator: ``(..., n_seeds, n_episodes)``.
    :param denominator: the same shape, or with shared episodes ``(..., 1, n_episodes)`` for
        a reference without seeds (broadcast over the seeds).
    :param shared_episodes: the crossed design.
    :param confidence: the confidence level.
    :return: ``(ratio, lo, hi)``.
    :raises AgentInputError: when the denominator's mean is 0 or its rows do not match.
    """
    num = episode_matrix(numerator, "numerator")
    den = episode_matrix(denominator, "denominator")
    if not shared_episodes and den.shape[-2] != num.shape[-2]:
        raise AgentInputError(
            f"denominator has {den.shape[-2]} rows for {num.shape[-2]} seeds: with own episodes "
            "per seed (shared_episodes=False) the reference needs one row per seed"
        )
    den = np.broadcast_to(den, num.shape)
    den_mean = den.mean(axis=(-2, -1))
    if np.any(den_mean == 0):
        raise AgentInputError("denominator has mean 0: the ratio is undefined")
    ratio = num.mean(axis=(-2, -1)) / den_mean
    lin = (num - ratio[..., None, None] * den) / den_mean[..., None, None]
    _, var, df = mean_var_df(lin, shared_episodes=shared_episodes)
    half = sps.t.ppf(0.5 + confidence / 2, df) * np.sqrt(var)
    lo = ratio - half
    if (np.all(num <= 0) and np.all(den < 0)) or (np.all(num >= 0) and np.all(den > 0)):
        # one sign throughout (two losses, say) makes the ratio ≥ 0: an end below 0 says
        # nothing, so it is clipped, as a cost's is (coverage can only gain)
        lo = np.maximum(lo, 0.0)
    return ratio, lo, ratio + half


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> float:
    """rliable's probability of improvement of one task: ``P(X > Y) + P(X = Y)/2`` over all
    pairs of runs (the Mann–Whitney U over ``n_x·n_y``; higher is better).

    :param x: one score per run of arm X (e.g. its per-seed mean return).
    :param y: one score per run of arm Y.
    :return: the probability, in ``[0, 1]``.
    """
    a = _values(x)[:, None]
    b = _values(y)[None, :]
    return float(np.mean((a > b) + 0.5 * (a == b)))
