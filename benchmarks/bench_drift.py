"""What certifying a drifting stiffness costs: :mod:`shields.drift`'s remainder on bang-bang
episodes, and its per-step time.

For each rate ``ρ`` (0.2, 1 and 4 per second) the exoskeleton is simulated open loop from rest
(classical Runge-Kutta on 50 sub-steps a period, the simulator of
``tests/shields/test_drift.py``) with ``kh(t)`` rate-limited at ``ρ`` inside ``[4, 12]`` (a
triangle wave at the full rate, and random slopes, each twice) under bang-bang forces ``±ū``
(half of them pushing with the stiffness's direction). At every sample it counts the breaches
``B > B̂`` of (35) alone and ``B > B̂ + R``, and reports the mean remainder ``R``.

Usage: ``python -m benchmarks.bench_drift [--quick]`` from the repository root.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

from safe_exo_env.exo import paper_problem
from shields import synthesize
from shields.drift import DriftBound
from shields.estimator import BatchEstimator, EstimatorModel
from tests.shields.test_drift import H, bang_bang, exo_paths, run_open_loop

RATES = (0.2, 1.0, 4.0)


def remainder_rows(steps: int, substeps: int, seed: int = 0) -> list[dict[str, float]]:
    """One row per rate: steps, mean ``R``, breaches of (35) alone and of ``B̂ + R``.

    :param steps: periods per episode.
    :param substeps: Runge-Kutta sub-steps per period.
    :param seed: the generator's seed.
    """
    cert = synthesize(paper_problem())
    rows = []
    for rate in RATES:
        rng = np.random.default_rng(seed)
        kinds = ["triangle", "random"] * 2
        a, b, kh = exo_paths(rng, kinds, steps, rate, substeps=substeps)
        u = bang_bang(rng, len(kinds), steps, cert.u_max, kh, substeps=substeps)
        B, b_hat, rem = run_open_loop(cert, a, b, u, rate, substeps=substeps)
        rows.append(
            {
                "rate": rate,
                "samples": int(B[:, 1:].size),
                "mean_R": float(rem[:, 1:].mean()),
                "breaches_35": int((B > b_hat).sum()),
                "breaches_with_R": int((B > b_hat + rem).sum()),
            }
        )
    return rows


def step_times(
    sizes: Sequence[int] = (1, 512), repeats: int = 2000
) -> dict[int, tuple[float, float]]:
    """Microseconds per step of ``DriftBound.update`` and, beside it, of the estimator's own
    update plus ``barrier_bound`` (35), at ``ρ = 1``.

    :param sizes: batch sizes.
    :param repeats: steps timed.
    """
    cert = synthesize(paper_problem())
    out = {}
    for n in sizes:
        rng = np.random.default_rng(n)
        drift = DriftBound.build(cert, H, 1.0, num_envs=n)
        est = BatchEstimator(EstimatorModel.build(cert, H, output_slab=False), n)
        u, y0, y1 = (rng.uniform(-1, 1, n) for _ in range(3))
        t0 = time.perf_counter()
        for _ in range(repeats):
            drift.update(u, y0, y1)
        t1 = time.perf_counter()
        for _ in range(repeats):
            est.update(y0, y1, u)
            est.barrier_bound()
        t2 = time.perf_counter()
        out[n] = ((t1 - t0) / repeats * 1e6, (t2 - t1) / repeats * 1e6)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table.

    :param argv: the arguments (None: ``sys.argv[1:]``).
    :return: 0.
    """
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_drift")
    parser.add_argument("--quick", action="store_true", help="1,000 steps at 20 sub-steps")
    args = parser.parse_args(argv)
    # RK4 at h/50 is exact to ~1e-13 here (|λ| δ ≤ 0.005); B is compared at the samples
    steps, substeps = (1000, 20) if args.quick else (3000, 50)
    print(f"bang-bang, open loop from rest, dt = {H}, {substeps} sub-steps, 4 episodes a rate")
    print("rate (1/s) | samples | mean R | B > B̂ (35) | B > B̂ + R")
    for row in remainder_rows(steps, substeps):
        print(
            f"{row['rate']:10.1f} | {row['samples']:7d} | {row['mean_R']:.4f} | "
            f"{row['breaches_35']:10d} | {row['breaches_with_R']:9d}"
        )
    for n, (drift_us, est_us) in step_times().items():
        print(f"N = {n}: DriftBound.update {drift_us:.1f} µs/step; estimator + (35) {est_us:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
