"""Wall time of :func:`shields.synthesize` (SDPs (33)-(34) plus the eigenvalue check).

Run ``python -m benchmarks.bench_synthesis [--quick]``. Reports the median over a few runs,
after one warm-up run that absorbs cvxpy's import and first-compile cost (reported apart).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

from safe_exo_env.exo import paper_problem
from shields.plant import SafetySpec, UncertainPlant
from shields.problem import SynthesisProblem
from shields.synthesis import synthesize


def third_order_problem() -> SynthesisProblem:
    """A box-uncertain third-order plant: 16 vertices, three ellipsoids."""
    return SynthesisProblem(
        plant=UncertainPlant.from_intervals(
            [[6, 7], [11, 12], [5, 6]], [[0, 0], [0, 0], [5, 7]], name="third-order-box"
        ),
        spec=SafetySpec(F=[[0.0, 0.5, 0.0], [0.0, 0.0, 0.2]], u_max=1.0),
        k=-0.5,
        directions=[[1, 0, 0], [1, 1, 1], [0, 1, 0]],
        alpha0=0.3,
    )


def _time(problem: SynthesisProblem, repeats: int) -> dict[str, Any]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        cert = synthesize(problem)
        times.append(time.perf_counter() - t0)
    return {
        "median_s": statistics.median(times),
        "min_s": min(times),
        "repeats": repeats,
        "n": cert.n,
        "vertices": cert.plant.n_vertices,
        "ellipsoids": len(cert.Q),
        "alpha": cert.alpha,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """Median synthesis time for the paper's plant and a third-order box plant.

    :param quick: fewer repetitions (a smoke run).
    """
    repeats = 3 if quick else 7
    t0 = time.perf_counter()
    synthesize(paper_problem())
    warmup = time.perf_counter() - t0
    return {
        "warmup_s": warmup,
        "paper": _time(paper_problem(), repeats),
        "third_order": _time(third_order_problem(), repeats),
    }


def main() -> None:
    """Print the figures of :func:`run`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 runs per problem instead of 7")
    parser.add_argument("--json", action="store_true", help="print the result dict as JSON")
    args = parser.parse_args()
    result = run(quick=args.quick)
    if args.json:
        print(json.dumps(result))
        return
    print(f"first call (cvxpy set-up, warm caches): {result['warmup_s']:.3f} s")
    for name in ("paper", "third_order"):
        r = result[name]
        print(
            f"{name:12s} n={r['n']} vertices={r['vertices']:2d} ellipsoids={r['ellipsoids']}: "
            f"median {r['median_s'] * 1e3:.1f} ms (min {r['min_s'] * 1e3:.1f} ms, "
            f"{r['repeats']} runs), alpha = {r['alpha']:.4f}"
        )
    ratio = result["third_order"]["median_s"] / result["paper"]["median_s"]
    print(f"third_order / paper time ratio: {ratio:.2f}")


if __name__ == "__main__":
    main()
