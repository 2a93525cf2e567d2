"""Composite-norm (21) throughput: :class:`shields.norms.CompositeNorm` vs the cvxpy SDP oracle.

Run ``python -m benchmarks.bench_norms [--quick]``. Both sides are timed in the same run on the
same points; the oracle is the SDP ``min t s.t. [[t, xᵀ], [x, Σ γ_j Q_j]] ⪰ 0``, ``γ`` in the
simplex, compiled once (``x`` a parameter) and re-solved per point with Clarabel at tightened
tolerances. Cases: the paper-like pair of ellipsoids (n = 2, N = 2, from (30)-(33) on the
exoskeleton example) at batch 1, 2 and 10 000, and a general case (n = 3, N = 3).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from benchmarks.oracle import sdp_oracle
from shields.norms import CompositeNorm

# (30)-(33) for the exoskeleton example (directions [1, 0] and [1, 12], α0 = 0.5), rounded.
PAPER_Q = (
    np.array([[1.0, 0.680876], [0.680876, 10.356669]]),
    np.array([[1.0, 11.319124], [11.319124, 138.015634]]),
)
GENERAL_Q = (
    np.array([[1.0, 0.2, 0.0], [0.2, 0.5, 0.1], [0.0, 0.1, 2.0]]),
    np.array([[0.3, 0.0, 0.1], [0.0, 2.0, -0.4], [0.1, -0.4, 0.8]]),
    np.array([[1.5, -0.6, 0.2], [-0.6, 1.0, 0.0], [0.2, 0.0, 0.4]]),
)


def _seconds_per_call(fn: Callable[[], object], budget: float) -> float:
    """Best of 3 timing rounds of at least ``budget / 3`` seconds each."""
    fn()
    best = np.inf
    for _ in range(3):
        calls, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < budget / 3 or calls == 0:
            fn()
            calls += 1
        best = min(best, elapsed / calls)
    return best


def run(quick: bool = False) -> dict:
    """Measure both sides; return ``{"rows": [...]}``, one row per (case, batch)."""
    budget = 0.15 if quick else 1.0
    n_oracle = 10 if quick else 40
    rng = np.random.default_rng(0)
    rows = []
    for case, Q, batches in (
        ("paper n=2 N=2", PAPER_Q, (1, 2, 10_000)),
        ("general n=3 N=3", GENERAL_Q, (1, 2, 1_000 if quick else 10_000)),
    ):
        norm = CompositeNorm(Q)
        oracle = sdp_oracle(Q)
        P = rng.normal(size=(n_oracle, norm.n))
        P /= norm(P)[:, None] / rng.uniform(0.5, 1.5, size=(n_oracle, 1))
        start = time.perf_counter()
        ref = np.array([oracle(p) for p in P])
        oracle_rate = n_oracle / (time.perf_counter() - start)
        err = float(np.max(np.abs(norm(P) - ref) / ref))
        for batch in batches:
            X = np.ascontiguousarray(P[rng.integers(0, n_oracle, size=batch)])
            out = np.empty(batch)
            t_into = _seconds_per_call(lambda X=X, out=out, norm=norm: norm.into(X, out), budget)
            t_call = _seconds_per_call(lambda X=X, norm=norm: norm(X), budget)
            rows.append(
                {
                    "case": case,
                    "batch": batch,
                    "us_per_call_into": 1e6 * t_into,
                    "us_per_call": 1e6 * t_call,
                    "evals_per_s": batch / t_into,
                    "oracle_evals_per_s": oracle_rate,
                    "speedup": batch / t_into / oracle_rate,
                    "max_rel_err_vs_oracle": err,
                }
            )
    return {"rows": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short timing rounds")
    result = run(quick=parser.parse_args().quick)
    head = ("case", "batch", "µs/into", "µs/call", "evals/s", "oracle/s", "ratio", "max rel err")
    print("{:<16} {:>6} {:>9} {:>9} {:>11} {:>9} {:>10} {:>11}".format(*head))
    for r in result["rows"]:
        print(
            f"{r['case']:<16} {r['batch']:>6} {r['us_per_call_into']:>9.2f} "
            f"{r['us_per_call']:>9.2f} {r['evals_per_s']:>11.3g} {r['oracle_evals_per_s']:>9.3g} "
            f"{r['speedup']:>10.3g} {r['max_rel_err_vs_oracle']:>11.1e}"
        )


if __name__ == "__main__":
    main()
