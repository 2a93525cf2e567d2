"""PPO training throughput (env-steps/s), shielded vs unshielded, measured side by side.

Both arms use the packaged hyperparameters (4 envs, 512 steps per env per rollout, one torch
thread) and the same seeds; short runs alternate in ABBA order so that a slow phase of a shared
machine hits both arms alike. Only ``model.learn`` is timed (rollouts and updates, no
evaluation). The goal is a shield that costs at most 10% of training throughput
(``ratio >= 0.9``).

Usage: ``python -m benchmarks.bench_training [--quick]``
"""

from __future__ import annotations

import argparse
import json
import statistics
from typing import Any

from agents.train import RunTask, make_run_config, train_model


def _steps_per_s(arm: str, seed: int, timesteps: int) -> float:
    config = make_run_config(arm, seed, timesteps=timesteps, eval_episodes=1)
    _, train, wall = train_model(RunTask(config))
    return train["timesteps"] / wall


def run(quick: bool = False) -> dict[str, Any]:
    """Measure both arms; return medians, every sample and the shielded/unshielded ratio."""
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
        "samples": samples,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats")
    result = run(quick=parser.parse_args().quick)
    print(json.dumps(result, indent=2))
    print(
        f"PPO training: unshielded {result['unshielded_steps_per_s']:.0f} steps/s, shielded "
        f"{result['shielded_steps_per_s']:.0f} steps/s, ratio "
        f"{result['ratio_shielded_over_unshielded']:.3f} (goal >= 0.90)"
    )


if __name__ == "__main__":
    main()
