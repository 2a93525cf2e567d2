"""PPO training throughput (env-steps/s), shielded vs unshielded, measured side by side.

Both arms use the packaged hyperparameters (4 envs, 512 steps per env per rollout, one torch
thread) and the same seeds, on the path ``safe-exo train`` and ``compare`` use
(:func:`agents.train.train_model`); short runs alternate in ABBA order so that a slow phase of a
shared machine hits both arms alike. Only ``model.learn`` is timed (rollouts and updates, no
evaluation). The goal is a shield that costs at most 5% of training throughput
(``ratio >= RATIO_GOAL = 0.95``).

Usage: ``python -m benchmarks.bench_training [--quick]`` from the repository root.
"""

from __future__ import annotations

import argparse
import json
import statistics
from typing import Any

from agents.config import make_run_config
from agents.train import RunTask, train_model

#: Shielded over unshielded training throughput must be at least this.
RATIO_GOAL = 0.95


def _steps_per_s(arm: str, seed: int, timesteps: int) -> float:
    config = make_run_config(arm, seed, timesteps=timesteps, eval_episodes=1)
    _, train, wall = train_model(RunTask(config))
    return train["timesteps"] / wall


def run(quick: bool = False) -> dict[str, Any]:
    """Measure both arms.

    :param quick: 2 rollouts per run and 2 runs per arm (else 8 rollouts, 3 runs).
    :return: medians, every sample, the shielded/unshielded ratio and whether it meets
        :data:`RATIO_GOAL`.
    """
    timesteps = 4096 if quick else 16_384  # 2 or 8 rollouts of 4 x 512 steps
    pairs = 2 if quick else 3
    samples: dict[str, list[float]] = {"unshielded": [], "shielded": []}
    for i in range(pairs):
        order = ("unshielded", "shielded") if i % 2 == 0 else ("shielded", "unshielded")
        for arm in order:
            samples[arm].append(_steps_per_s(arm, seed=i, timesteps=timesteps))
    med = {arm: statistics.median(v) for arm, v in samples.items()}
    ratio = med["shielded"] / med["unshielded"]
    return {
        "timesteps_per_run": timesteps,
        "runs_per_arm": pairs,
        "unshielded_steps_per_s": med["unshielded"],
        "shielded_steps_per_s": med["shielded"],
        "ratio_shielded_over_unshielded": ratio,
        "shield_overhead": 1.0 - ratio,
        "ratio_goal": RATIO_GOAL,
        "meets_goal": bool(ratio >= RATIO_GOAL),
        "samples": samples,
    }


def main() -> None:
    """``python -m benchmarks.bench_training [--quick]``: print the result and a summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats")
    result = run(quick=parser.parse_args().quick)
    print(json.dumps(result, indent=2))
    print(
        f"PPO training: unshielded {result['unshielded_steps_per_s']:.0f} steps/s, shielded "
        f"{result['shielded_steps_per_s']:.0f} steps/s, ratio "
        f"{result['ratio_shielded_over_unshielded']:.3f} (goal >= {RATIO_GOAL:.2f})"
    )


if __name__ == "__main__":
    main()
