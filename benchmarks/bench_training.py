"""PPO training throughput (env-steps/s) of both training paths, measured side by side.

Paths (see :mod:`agents.envs`): ``vector`` (the native vector env, shielded by
``VectorBarrierShield``, through :class:`agents.SB3VecEnv`; what ``safe-exo train`` and
``compare`` use) and ``dummy`` (SB3's ``DummyVecEnv`` of single envs, shielded by
``BarrierShield``; the path training used before). Both use the packaged hyperparameters
(16 envs x 128 steps per rollout, one torch thread) and the same seeds, through
:func:`agents.train.train_model`. Short runs of the four (path, arm) pairs alternate in
rotating order, so that a slow phase of a shared machine hits all alike; medians are reported.
Only ``model.learn`` is timed (rollouts and updates, no evaluation).

Goal: on the path training uses, shielded throughput is at least ``RATIO_GOAL = 0.95`` of
unshielded.

Usage: ``python -m benchmarks.bench_training [--quick]`` from the repository root.
"""

from __future__ import annotations

import argparse
import json
import statistics
from typing import Any

from agents.config import make_run_config
from agents.train import RunTask, train_model

#: Shielded over unshielded training throughput (training path) must be at least this.
RATIO_GOAL = 0.95
PATHS = ("vector", "dummy")
ARMS = ("unshielded", "shielded")


def _steps_per_s(path: str, arm: str, seed: int, timesteps: int) -> float:
    config = make_run_config(arm, seed, timesteps=timesteps, eval_episodes=1, vec_env=path)
    _, train, wall = train_model(RunTask(config))
    return train["timesteps"] / wall


def run(quick: bool = False) -> dict[str, Any]:
    """Measure both paths and both arms.

    :param quick: 2 rollouts per run and 2 runs per pair (else 6 rollouts, 3 runs).
    :return: medians per path and arm, every sample, the shielded/unshielded ratio per path,
        the vector/dummy speed-up per arm, and whether the training path meets
        :data:`RATIO_GOAL`.
    """
    timesteps = 4096 if quick else 12_288  # 2 or 6 rollouts of 16 x 128 steps
    repeats = 2 if quick else 3
    pairs = [(p, a) for p in PATHS for a in ARMS]
    samples: dict[str, dict[str, list[float]]] = {p: {a: [] for a in ARMS} for p in PATHS}
    for i in range(repeats):
        for path, arm in pairs[i % len(pairs) :] + pairs[: i % len(pairs)]:
            samples[path][arm].append(_steps_per_s(path, arm, seed=i, timesteps=timesteps))
    med = {p: {a: statistics.median(samples[p][a]) for a in ARMS} for p in PATHS}
    ratio = {p: med[p]["shielded"] / med[p]["unshielded"] for p in PATHS}
    return {
        "timesteps_per_run": timesteps,
        "runs_per_pair": repeats,
        "steps_per_s": med,
        # the training path's figures under the names the benchmark table has always used
        "unshielded_steps_per_s": med["vector"]["unshielded"],
        "shielded_steps_per_s": med["vector"]["shielded"],
        "ratio_shielded_over_unshielded": ratio["vector"],
        "ratio_by_path": ratio,
        "speedup_vector_over_dummy": {a: med["vector"][a] / med["dummy"][a] for a in ARMS},
        "shield_overhead": 1.0 - ratio["vector"],
        "ratio_goal": RATIO_GOAL,
        "meets_goal": bool(ratio["vector"] >= RATIO_GOAL),
        "samples": samples,
    }


def main() -> None:
    """``python -m benchmarks.bench_training [--quick]``: print the result and a summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats")
    result = run(quick=parser.parse_args().quick)
    print(json.dumps(result, indent=2))
    for path in PATHS:
        s = result["steps_per_s"][path]
        print(
            f"PPO training, {path} path: unshielded {s['unshielded']:.0f} steps/s, shielded "
            f"{s['shielded']:.0f} steps/s, ratio {result['ratio_by_path'][path]:.3f}"
        )
    print(
        f"vector path over dummy path: {result['speedup_vector_over_dummy']['shielded']:.2f}x "
        f"(shielded); goal shielded/unshielded >= {RATIO_GOAL:.2f} on the vector path: "
        f"{'met' if result['meets_goal'] else 'not met'}"
    )


if __name__ == "__main__":
    main()
