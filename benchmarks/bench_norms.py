"""Composite-norm (21) speed and accuracy: :class:`shields.norms.CompositeNorm` vs the SDP oracle.

Run ``python -m benchmarks.bench_norms [--quick]`` from the repository root. Everything is
measured in one run on the same points: the SDP oracle ``min t s.t. [[t, xᵀ], [x, Σ γ_j Q_j]]
⪰ 0`` (:mod:`tests.oracles`, Clarabel), and ``CompositeNorm.into`` with ``method="auto"`` and,
as the baseline of the simplex search without its exact edge stage, ``method="general"``.

Cases: the two ellipsoids of the shipped exoskeleton certificate (n = 2, N = 2, loaded from
``safe_exo_env/data``), the hand-picked n = 3, N = 3 case of earlier versions, and three and
four elongated ellipsoids in n = 3 (drawn from a seeded generator so that none contains
another). Batch 1 is timed point by point over all oracle
points (the mean and the slowest are reported: the cost depends on how many ellipsoids are
active at the optimum), larger batches on random rows.
"""

from __future__ import annotations

import argparse
import importlib.resources
import time
from collections.abc import Callable, Sequence
from functools import partial

import numpy as np

from shields import Certificate
from shields.norms import CompositeNorm
from tests.oracles import sdp_oracle

#: The hand-picked general case of the benchmark before issue 12 (its README row: 191 µs at
#: batch 1), kept so that the figures can be compared across versions.
HAND_PICKED_Q = (
    np.array([[1.0, 0.2, 0.0], [0.2, 0.5, 0.1], [0.0, 0.1, 2.0]]),
    np.array([[0.3, 0.0, 0.1], [0.0, 2.0, -0.4], [0.1, -0.4, 0.8]]),
    np.array([[1.5, -0.6, 0.2], [-0.6, 1.0, 0.0], [0.2, 0.0, 0.4]]),
)


def exo_ellipsoids() -> tuple[np.ndarray, ...]:
    """The ``Q_j`` of the certificate shipped with ``safe_exo_env``."""
    path = importlib.resources.files("safe_exo_env") / "data" / "exo_certificate.json"
    with importlib.resources.as_file(path) as file:
        return tuple(Certificate.load(file).Q)


def elongated_ellipsoids(n: int, N: int, seed: int) -> tuple[np.ndarray, ...]:
    """``N`` ellipsoids in ``R^n``, each long (semi-axis 1) along a random direction and short
    (semi-axes 0.2-0.5) across it, so that none contains another.

    :param n: the dimension.
    :param N: the number of ellipsoids.
    :param seed: the generator's seed.
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(N):
        U, _ = np.linalg.qr(rng.normal(size=(n, n)))
        axes = np.concatenate([[1.0], rng.uniform(0.2, 0.5, size=n - 1)])
        out.append((U * axes**2) @ U.T)
    return tuple(out)


def _seconds_per_call(fn: Callable[[], object], budget: float, rounds: int = 15) -> float:
    """Best of ``rounds`` timing rounds of at least ``budget / rounds`` seconds each.

    The rounds are short (about 2 ms for a point at batch 1) so that on a shared, loaded
    machine some of them run without being preempted: the best measures the code, not the
    load (three rounds of 8 ms each read up to 1.6x the quiet figure on 2 busy cores).
    """
    fn()
    best = np.inf
    for _ in range(rounds):
        calls, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < budget / rounds or calls == 0:
            fn()
            calls += 1
        best = min(best, elapsed / calls)
    return best


def _case_rows(
    case: str, Q: Sequence[np.ndarray], batches: Sequence[int], n_points: int, budget: float
) -> list[dict]:
    rng = np.random.default_rng(len(Q) * 10 + Q[0].shape[0])
    oracle = sdp_oracle(Q)
    auto = CompositeNorm(Q)
    for j, k in ((j, k) for j in range(len(Q)) for k in range(len(Q)) if j != k):
        Linv = np.linalg.inv(np.linalg.cholesky(Q[k]))
        if np.linalg.eigvalsh(Linv @ Q[j] @ Linv.T)[-1] <= 1.0:
            raise RuntimeError(f"{case}: ellipsoid {j} lies inside ellipsoid {k}")
    P = rng.normal(size=(n_points, auto.n))
    P *= rng.uniform(0.5, 1.5, size=(n_points, 1)) / auto(P)[:, None]  # around the unit sphere
    start = time.perf_counter()
    ref = np.array([oracle(p) for p in P])
    oracle_rate = n_points / (time.perf_counter() - start)
    rows = []
    for method in ("auto", "general"):
        norm = auto if method == "auto" else CompositeNorm(Q, method="general")
        err = float(np.max(np.abs(norm(P) - ref) / ref))
        for batch in batches:
            t_into, t_max, t_call = _timings(
                norm, P if batch == 1 else rng.normal(size=(batch, auto.n)), batch == 1, budget
            )
            rows.append(
                {
                    "case": f"{case} {method}",
                    "batch": batch,
                    "us_per_call_into": 1e6 * t_into,
                    "us_per_call_into_max": 1e6 * t_max,
                    "us_per_call": 1e6 * t_call,
                    "evals_per_s": batch / t_into,
                    "oracle_evals_per_s": oracle_rate,
                    "speedup": batch / t_into / oracle_rate,
                    "max_rel_err_vs_oracle": err,
                }
            )
    return rows


def _timings(
    norm: CompositeNorm, X: np.ndarray, one_by_one: bool, budget: float
) -> tuple[float, float, float]:
    """``(into, slowest into, __call__)`` in seconds per call: on all of ``X`` at once, or,
    with ``one_by_one``, on each row as a batch of 1 (mean over the rows, and the slowest)."""
    batches = [X[i : i + 1].copy() for i in range(len(X))] if one_by_one else [X]
    share = budget / len(batches)
    t_into = [_seconds_per_call(partial(norm.into, B, np.empty(len(B))), share) for B in batches]
    t_call = [_seconds_per_call(partial(norm, B), share) for B in batches]
    return float(np.mean(t_into)), float(np.max(t_into)), float(np.mean(t_call))


def run(quick: bool = False) -> dict:
    """Measure every case; return ``{"rows": [...]}``, one row per (case and method, batch).

    :param quick: shorten every loop (a smoke run).
    """
    budget = 0.15 if quick else 1.0
    n_points = 10 if quick else 40
    rows = _case_rows("exo n=2 N=2", exo_ellipsoids(), (1, 2, 512, 10_000), n_points, budget)
    rows += _case_rows("hand n=3 N=3", HAND_PICKED_Q, (1, 512), n_points, budget)
    for N in (3, 4):
        Q = elongated_ellipsoids(3, N, seed=N)
        rows += _case_rows(f"n=3 N={N}", Q, (1, 512), n_points, budget)
    return {"rows": rows}


def main() -> None:
    """Print the figures of :func:`run`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short timing rounds")
    result = run(quick=parser.parse_args().quick)
    head = ("case", "batch", "µs/into", "max µs", "µs/call", "oracle/s", "ratio", "max rel err")
    print("{:<20} {:>6} {:>9} {:>9} {:>9} {:>9} {:>10} {:>11}".format(*head))
    for r in result["rows"]:
        print(
            f"{r['case']:<20} {r['batch']:>6} {r['us_per_call_into']:>9.2f} "
            f"{r['us_per_call_into_max']:>9.2f} {r['us_per_call']:>9.2f} "
            f"{r['oracle_evals_per_s']:>9.3g} {r['speedup']:>10.3g} "
            f"{r['max_rel_err_vs_oracle']:>11.1e}"
        )


if __name__ == "__main__":
    main()
