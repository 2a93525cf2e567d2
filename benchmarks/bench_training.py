"""PPO training throughput (env-steps/s), shielded against unshielded, in interleaved pairs.

Paths (see :mod:`agents.training.envs`): ``vector`` (the native vector env, shielded by
``VectorBarrierShield``, through :class:`agents.SB3VecEnv`; what ``safe-exo train`` and
``compare`` use) and ``dummy`` (SB3's ``DummyVecEnv`` of single envs, shielded by
``BarrierShield``; the path training used before).

Method. The four (path, arm) models are built once, in this process, as
:func:`agents.training.train.train_model` builds them (packaged hyperparameters: 32 envs x 64 steps
per rollout; one torch thread; the same seed; the same :class:`agents.training.callbacks.
SafetyLoggerCallback`), and each trains one rollout to warm up. Then every round trains each
model for one more rollout and its update (``model.learn(2048, reset_num_timesteps=False)``),
timed from SB3's training start to its end, so only rollouts and updates count. The two arms of
a path run back to back, and the order flips every round (``u s`` then ``s u``, the paths
reversed too), so that a slow spell of a shared machine, which lasts seconds, hits both runs of
a pair alike and a drift cancels. Each pair gives one ratio of shielded over unshielded
throughput; the result is the median of the pairs' ratios, with a distribution-free 95%
confidence interval of that median (two order statistics, :func:`median_ci`) and the quartiles.

Goal: on the path training uses, the median ratio is at least ``RATIO_GOAL = 0.88`` (the
earlier 0.95 was retired: it was measured to need the shield's arithmetic at about a third of
its cost, below the count of numpy calls its rules need; the bookkeeping row shows the floor).

Reference (vector path only): ``bookkeeping``, the shielded stack whose shield does no
arithmetic: it passes every action and reports a fixed ``info["shield"]`` of the same keys
(:data:`shields.logic.INFO_KEYS`). Its ratio to the unshielded arm, paired the same way, is the
cost of the info schema alone (SB3 needs it split into one dict per env), so the table tells
that cost from the cost of the shield's arithmetic.

Usage: ``python -m benchmarks.bench_training [--quick]`` from the repository root.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from agents.training.callbacks import SafetyLoggerCallback
from agents.training.config import make_run_config, ppo_arguments
from agents.training.envs import make_train_env

#: Shielded over unshielded training throughput (training path) must be at least this.
RATIO_GOAL = 0.88
PATHS = ("vector", "dummy")
ARMS = ("unshielded", "shielded")
#: The reference arm (see the module docstring), run on the vector path after the two arms.
BOOKKEEPING = "bookkeeping"
ARMS_BY_PATH = {"vector": (*ARMS, BOOKKEEPING), "dummy": ARMS}
#: Timed rounds (each: one rollout and update of every model): about 1 s a round on the shared
#: 2-core machine of the README's table, some 60 s in all with the set-up (quick: some 15 s).
ROUNDS, QUICK_ROUNDS = 50, 6


def median_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """A distribution-free confidence interval of the median: ``[x_(j), x_(n+1-j)]`` of the
    sorted values, with the largest ``j`` whose two-sided binomial tail stays within
    ``1 - level`` (for fewer than 6 values no ``j`` does; then the range is returned).

    :param values: the samples (at least one).
    :param level: the confidence level.
    :return: ``(low, high)``.
    """
    xs = sorted(values)
    n = len(xs)
    tail, j = 0.0, 0
    # P(Bin(n, 1/2) <= j - 1) <= (1 - level) / 2 holds for j = 1, 2, ... up to the largest j
    while j < n // 2 and tail + math.comb(n, j) / 2**n <= (1.0 - level) / 2.0:
        tail += math.comb(n, j) / 2**n
        j += 1
    j = max(j, 1)
    return xs[j - 1], xs[n - j]


def _spread(ratios: Sequence[float]) -> dict[str, Any]:
    q1, _, q3 = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else (ratios[0],) * 3
    lo, hi = median_ci(ratios)
    return {
        "median": statistics.median(ratios),
        "ci95": [lo, hi],
        "quartiles": [q1, q3],
        "pairs": len(ratios),
    }


class _Stopwatch(BaseCallback):
    """The span of one ``learn`` call from SB3's training start to its end: rollouts and
    updates, without ``learn``'s own set-up (logger, callbacks)."""

    def __init__(self) -> None:
        super().__init__(0)
        self.started = self.ended = 0.0

    def _on_training_start(self) -> None:
        self.started = time.perf_counter()

    def _on_training_end(self) -> None:
        self.ended = time.perf_counter()

    def _on_step(self) -> bool:
        return True


def _bookkeeping_only(venv: Any) -> None:
    """Make the vector shield in an SB3 stack pass every action and report a fixed
    ``info["shield"]`` with every key of the schema (the :data:`BOOKKEEPING` arm)."""
    from shields import VectorBarrierShield
    from shields.logic import INFO_KEYS

    shield = venv
    while not isinstance(shield, VectorBarrierShield):
        shield = shield.venv
    n = shield.num_envs
    flags, values, counts = np.zeros(n, bool), np.zeros(n), np.zeros(n, np.int64)
    report = {k: counts if k.startswith("episode_") else values for k in INFO_KEYS}
    report.update(active=flags, overridden=flags, invalid_proposal=flags)
    inner = shield.env

    def step(actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        obs, reward, terminated, truncated, info = inner.step(actions)
        info = dict(info)
        info["shield"] = dict(report)
        info["_shield"] = shield.core.all_envs
        return obs, reward, terminated, truncated, info

    shield.step = step


class _Trainer:
    """One (path, arm) model, built as :func:`agents.training.train.train_model` builds it.

    :param path: where the trainer's files go.
    :param arm: the arm trained.
    :param seed: the training seed.
    """

    def __init__(self, path: str, arm: str, seed: int) -> None:
        config = make_run_config(
            "shielded" if arm == BOOKKEEPING else arm, seed, eval_episodes=1, vec_env=path
        )
        torch.set_num_threads(1)
        set_random_seed(config.seed)
        policy, hp = ppo_arguments(config.hyperparams)
        self.venv = make_train_env(config)
        if arm == BOOKKEEPING:
            _bookkeeping_only(self.venv)
        self.model = PPO(policy, self.venv, seed=config.seed, device="cpu", verbose=0, **hp)
        self.steps = int(hp["n_steps"]) * config.n_envs  # one rollout
        self.stopwatch = _Stopwatch()
        self.callbacks = [SafetyLoggerCallback(), self.stopwatch]

    def steps_per_s(self) -> float:
        """Train one more rollout and its update; return its env-steps per second."""
        before = self.model.num_timesteps
        self.model.learn(self.steps, callback=self.callbacks, reset_num_timesteps=False)
        watch = self.stopwatch
        return (self.model.num_timesteps - before) / (watch.ended - watch.started)


def run(quick: bool = False) -> dict[str, Any]:
    """Measure both paths and both arms (and the reference) in interleaved pairs.

    :param quick: :data:`QUICK_ROUNDS` rounds (else :data:`ROUNDS`).
    :return: the median ratio per path with its 95% interval and quartiles, every pair's
        ratio and every run's throughput, the :data:`BOOKKEEPING` reference's ratio, the
        median throughput per path and arm, the vector/dummy speed-up per arm (median of the
        per-round ratios), and whether the training path meets :data:`RATIO_GOAL`.
    """
    rounds = QUICK_ROUNDS if quick else ROUNDS
    trainers = {(p, a): _Trainer(p, a, seed=0) for p in PATHS for a in ARMS_BY_PATH[p]}
    for t in trainers.values():
        t.steps_per_s()  # warm-up: first calls into torch, the envs' first reset
    samples: dict[str, dict[str, list[float]]] = {
        p: {a: [] for a in ARMS_BY_PATH[p]} for p in PATHS
    }
    start = time.perf_counter()
    for i in range(rounds):
        flip = i % 2 == 1
        for path in reversed(PATHS) if flip else PATHS:
            arms = ARMS_BY_PATH[path]
            for arm in reversed(arms) if flip else arms:
                samples[path][arm].append(trainers[(path, arm)].steps_per_s())
    seconds = time.perf_counter() - start
    for t in trainers.values():
        t.venv.close()
    pair_ratios = {
        p: [s / u for u, s in zip(samples[p]["unshielded"], samples[p]["shielded"], strict=True)]
        for p in PATHS
    }
    spread = {p: _spread(pair_ratios[p]) for p in PATHS}
    vector = samples["vector"]
    bookkeeping = _spread(
        [k / u for u, k in zip(vector["unshielded"], vector[BOOKKEEPING], strict=True)]
    )
    med = {p: {a: statistics.median(samples[p][a]) for a in ARMS_BY_PATH[p]} for p in PATHS}
    speedup = {
        a: statistics.median(
            v / d for v, d in zip(samples["vector"][a], samples["dummy"][a], strict=True)
        )
        for a in ARMS
    }
    ratio = spread["vector"]["median"]
    return {
        "method": "median of interleaved back-to-back pairs, one rollout + update per run",
        "timesteps_per_run": trainers[("vector", "unshielded")].steps,
        "rounds": rounds,
        "timed_seconds": seconds,
        "steps_per_s": med,
        # the training path's figures under the names the benchmark table has always used
        "unshielded_steps_per_s": med["vector"]["unshielded"],
        "shielded_steps_per_s": med["vector"]["shielded"],
        "ratio_shielded_over_unshielded": ratio,
        "ratio_ci95": spread["vector"]["ci95"],
        "ratio_quartiles": spread["vector"]["quartiles"],
        "ratio_by_path": {p: spread[p]["median"] for p in PATHS},
        "ratio_spread_by_path": spread,
        "speedup_vector_over_dummy": speedup,
        "shield_overhead": 1.0 - ratio,
        "ratio_goal": RATIO_GOAL,
        "meets_goal": bool(ratio >= RATIO_GOAL),
        "ci95_above_goal": bool(spread["vector"]["ci95"][0] >= RATIO_GOAL),
        "bookkeeping_steps_per_s": med["vector"][BOOKKEEPING],
        "ratio_bookkeeping_over_unshielded": bookkeeping["median"],
        "ratio_bookkeeping_spread": bookkeeping,
        "pair_ratios": pair_ratios,
        "samples": samples,
    }


def main() -> None:
    """``python -m benchmarks.bench_training [--quick]``: print the result and a summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds")
    result = run(quick=parser.parse_args().quick)
    print(json.dumps(result, indent=2))
    for path in PATHS:
        s, r = result["steps_per_s"][path], result["ratio_spread_by_path"][path]
        print(
            f"PPO training, {path} path: unshielded {s['unshielded']:.0f} steps/s, shielded "
            f"{s['shielded']:.0f} steps/s (medians); shielded/unshielded {r['median']:.3f} "
            f"(median of {r['pairs']} pairs, 95% CI {r['ci95'][0]:.3f}-{r['ci95'][1]:.3f}, "
            f"quartiles {r['quartiles'][0]:.3f}-{r['quartiles'][1]:.3f})"
        )
    b = result["ratio_bookkeeping_spread"]
    print(
        f"the shield's bookkeeping alone (fixed info['shield'], no arithmetic), vector path: "
        f"{b['median']:.3f} of unshielded (95% CI {b['ci95'][0]:.3f}-{b['ci95'][1]:.3f})"
    )
    print(
        f"vector path over dummy path: {result['speedup_vector_over_dummy']['shielded']:.2f}x "
        f"(shielded); goal shielded/unshielded >= {RATIO_GOAL:.2f} on the vector path: "
        f"{'met' if result['meets_goal'] else 'not met'}"
    )


if __name__ == "__main__":
    main()
