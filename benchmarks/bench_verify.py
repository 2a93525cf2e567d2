"""``safe-exo verify``'s Monte Carlo throughput: shielded env-steps per second, batched path.

Run ``python -m benchmarks.bench_verify [--quick]``. One scenario of the default grid (the
greedy adversary on the stiff plant, starts inside ``Ω_c``) with many 1000-step episodes, the
way a user affords a 10⁴-episode check: the native vector env under ``VectorBarrierShield``,
batches of 1024 envs, two worker processes. The figure is the shielded arm's env-steps per
second of wall time over both workers (and, beside it, per CPU-second of one worker, which a
shared machine disturbs less). Goal: at least 10⁶ shielded env-steps/s on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from agents.verification.verify import run_verify
from benchmarks.rows import make_row

SUITE = "verify"
SCENARIO = "adversary/multisine/kh=12/inside"
#: Shielded env-steps per second that ``safe-exo verify`` must reach on 2 cores.
GOAL_STEPS_PER_S = 1e6


def run(quick: bool = False) -> dict[str, Any]:
    """Time one large verification run.

    :param quick: 1000 episodes instead of 4000.
    :return: ``rows`` (:func:`benchmarks.rows.make_row`) and the figures.
    """
    episodes = 1000 if quick else 4000
    workers = min(2, os.cpu_count() or 1)
    report = run_verify("exo", episodes=episodes, steps=1000, select=SCENARIO, workers=workers)
    rate = report.shielded_steps_per_second
    per_cpu = report.shielded_steps_per_cpu_second
    row = make_row(
        SUITE,
        f"safe-exo verify Monte Carlo, shielded env-steps per second ({workers} workers)",
        ("verify", rate),
        ("goal", GOAL_STEPS_PER_S),
        "env-steps/s",
        goal=f"≥ {GOAL_STEPS_PER_S:.0e} env-steps/s",
        meets_goal=bool(rate >= GOAL_STEPS_PER_S),
        note=(
            f"{report.shielded_steps:.2e} shielded steps of {SCENARIO}; "
            f"{per_cpu:.3g} per CPU-second of one worker; verdict "
            f"{'PASS' if report.passed else 'FAIL'}"
        ),
    )
    return {
        "rows": [row],
        "shielded_steps": report.shielded_steps,
        "shielded_steps_per_second": rate,
        "shielded_steps_per_cpu_second": per_cpu,
        "workers": workers,
        "passed": report.passed,
    }


def main() -> None:
    """Print the figures of :func:`run`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1000 episodes instead of 4000")
    args = parser.parse_args()
    print(json.dumps(run(quick=args.quick), indent=2, default=str))


if __name__ == "__main__":
    main()
