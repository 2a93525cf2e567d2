"""Cost of the barrier shield per step, shielded vs unshielded, measured side by side.

Run ``python -m benchmarks.bench_shield [--quick] [--json]``. Two measurements:

* **single env**: ``shields.BarrierShield(gymnasium.make("SafeExo-v0"))`` vs
  ``gymnasium.make("SafeExo-v0")`` and ``gymnasium.make("Pendulum-v1")``, all three in the
  same run. Goal: a shielded step costs at most 2x a ``Pendulum-v1`` step. The third-order
  example (16 vertices, n = 3) is measured alike; goal: its shielded/unshielded ratio at most
  twice the 2.22x of the former generated kernel.
* **vector env**: ``gymnasium.make_vec("SafeExo-v0", num_envs=N,
  vectorization_mode="vector_entry_point")`` vs ``shields.VectorBarrierShield`` over it, at
  N = 1, 8, 64, 512, in µs per env-step. Goal: the shield adds at most 0.25 µs per env-step at
  N = 512.

Both arms step the same precomputed random actions (uniform in the action box) and are timed
in alternating blocks (ABBA order) so that a slow phase of a shared machine hits both alike;
each figure is the median over blocks, by process CPU time (wall-clock figures alongside, see
:data:`CLOCK`). Only ``step`` is timed: episode resets (which rebuild the env's matrices) are
taken off the clock, so the vector envs are reset explicitly just before their autoreset would
fire. Construction (which solves the margin's SDPs once) is timed apart.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
import shields
from agents.verification.targets import third_order_module, third_order_shield

ENV_ID = "SafeExo-v0"
VECTOR_SIZES: tuple[int, ...] = (1, 8, 64, 512)
#: A shielded SafeExo-v0 step at most this many Pendulum-v1 steps (measured in the same run).
SINGLE_VS_PENDULUM_GOAL = 2.0
#: The third-order example's shielded/unshielded ratio: at most twice the 2.22x measured for
#: the generated single-env kernel this code replaced.
THIRD_ORDER_RATIO_GOAL = 2.0 * 2.22
#: µs the vector shield may add per env-step at N = VECTOR_GOAL_N.
VECTOR_ADDED_GOAL_US = 0.25
VECTOR_GOAL_N = 512
#: The clock of the headline figures. On a shared machine the wall clock also counts the time
#: other processes hold the core, which inflates the longer (shielded) blocks more often; the
#: process CPU time does not. Wall-clock figures are reported alongside under ``"wall"``.
CLOCK = "process_cpu"


@dataclass(frozen=True)
class Settings:
    """How much to measure.

    :param block: steps per timed single-env block.
    :param repeats: timed blocks per arm (after a short untimed warm-up block each).
    :param vector_env_steps: env-steps (steps x N) per timed vector block.
    :param max_vector_block: cap on the vector block length in steps.
    :param seed: seed of the actions and of the envs.
    """

    block: int = 2000
    repeats: int = 25
    vector_env_steps: int = 16_384
    max_vector_block: int = 2000
    seed: int = 0


FULL = Settings()
QUICK = Settings(block=500, repeats=5, vector_env_steps=4096, max_vector_block=500)


class _Runner:
    """Steps one env (single or vector) through a cyclic action list, resets off the clock.

    :param env: the env to step.
    :param actions: the actions, cycled.
    :param seed: the reset seed.
    :param horizon: steps between resets (None: the env's episodes).
    """

    def __init__(
        self, env: Any, actions: Sequence[Any], seed: int, horizon: int | None = None
    ) -> None:
        self.env = env
        self.actions = actions
        self.pos = 0
        # Vector envs autoreset inside step(); resetting just before that keeps it off the clock.
        self.horizon = horizon
        self.since_reset = 0
        self.resets = 0
        self.reset_seconds = 0.0
        env.reset(seed=seed)

    def _reset(self) -> tuple[float, float]:
        w0, c0 = time.perf_counter(), time.process_time()
        self.env.reset()
        self.resets += 1
        self.since_reset = 0
        w, c = time.perf_counter() - w0, time.process_time() - c0
        self.reset_seconds += w
        return w, c

    def block(self, steps: int) -> tuple[float, float]:
        """``(wall, cpu)`` seconds spent in ``step`` over ``steps`` steps, resets excluded.

        :param steps: the steps to time.
        """
        step, acts, n = self.env.step, self.actions, len(self.actions)
        pos, horizon, since = self.pos, self.horizon, self.since_reset
        paused_w = paused_c = 0.0
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            _, _, terminated, truncated, _ = step(acts[pos])
            pos = pos + 1 if pos + 1 < n else 0
            since += 1
            if (since >= horizon) if horizon is not None else (terminated or truncated):
                w, c = self._reset()
                paused_w += w
                paused_c += c
                since = 0
        wall = time.perf_counter() - w0 - paused_w
        cpu = time.process_time() - c0 - paused_c
        self.pos, self.since_reset = pos, since
        return wall, cpu


def _interleaved(
    runners: dict[str, _Runner], steps: int, repeats: int, per: int
) -> dict[str, dict[str, list[float]]]:
    """µs per env-step of each runner, ``{"cpu": {name: [...]}, "wall": {...}}``, over
    ``repeats`` blocks in ABBA order after a short warm-up block each."""
    names = list(runners)
    for name in names:
        runners[name].block(max(1, steps // 4))
    samples: dict[str, dict[str, list[float]]] = {
        clock: {name: [] for name in names} for clock in ("cpu", "wall")
    }
    for r in range(repeats):
        for name in names if r % 2 == 0 else names[::-1]:
            wall, cpu = runners[name].block(steps)
            samples["wall"][name].append(wall / (steps * per) * 1e6)
            samples["cpu"][name].append(cpu / (steps * per) * 1e6)
    return samples


def _medians(samples: dict[str, dict[str, list[float]]], clock: str) -> dict[str, float]:
    return {name: statistics.median(v) for name, v in samples[clock].items()}


def _single_runs(makers: dict[str, Callable[[], gym.Env]], s: Settings) -> dict[str, Any]:
    """Single envs stepped in interleaved blocks (µs/step, medians), both clocks.

    :param makers: name -> env factory; the one named ``"shielded"`` is timed at construction.
    :param s: how much to measure.
    """
    rng = np.random.default_rng(s.seed)
    actions = list(rng.uniform(-1.0, 1.0, size=(s.block, 1)).astype(np.float32))
    runners, construct_s = {}, None
    for name, make in makers.items():
        t0 = time.perf_counter()
        env = make()
        if name == "shielded":
            construct_s = time.perf_counter() - t0
        runners[name] = _Runner(env, actions, s.seed)
    samples = _interleaved(runners, s.block, s.repeats, 1)

    def figures(clock: str) -> dict[str, float]:
        med = _medians(samples, clock)
        out = {f"{name}_us_per_step": v for name, v in med.items()}
        out["ratio"] = med["shielded"] / med["unshielded"]
        out["added_us_per_step"] = med["shielded"] - med["unshielded"]
        if "pendulum" in med:
            out["ratio_to_pendulum"] = med["shielded"] / med["pendulum"]
        return out

    return {
        "clock": CLOCK,
        **figures("cpu"),
        "wall": figures("wall"),
        "samples_us": samples,
        "steps_per_block": s.block,
        "repeats": s.repeats,
        "resets": {k: r.resets for k, r in runners.items()},
        "reset_ms_mean": {
            k: (r.reset_seconds / r.resets * 1e3 if r.resets else None) for k, r in runners.items()
        },
        "shield_construct_s": construct_s,
    }


def run_single(quick: bool = False, settings: Settings | None = None) -> dict[str, Any]:
    """Single-env step: shielded vs unshielded vs ``Pendulum-v1`` (µs/step, medians).

    The headline figures are ``SafeExo-v0``'s, by process CPU time (see :data:`CLOCK`);
    ``"wall"`` holds the same figures by wall clock. ``"third_order"`` measures the README's
    "shield your own env" example (:mod:`agents.examples.third_order`, 16 vertices, n = 3).

    :param quick: shorter blocks and fewer repeats.
    :param settings: explicit settings (override ``quick``).
    """
    s = settings or (QUICK if quick else FULL)
    head = _single_runs(
        {
            "pendulum": lambda: gym.make("Pendulum-v1"),
            "unshielded": lambda: gym.make(ENV_ID),
            "shielded": lambda: shields.BarrierShield(gym.make(ENV_ID)),
        },
        s,
    )
    example = third_order_module().ThirdOrderEnv
    reuse = _single_runs(
        {"unshielded": example, "shielded": lambda: third_order_shield(example())}, s
    )
    return {
        **head,
        "ratio_goal": SINGLE_VS_PENDULUM_GOAL,
        "meets_goal": bool(head["ratio_to_pendulum"] <= SINGLE_VS_PENDULUM_GOAL),
        "third_order": {
            **reuse,
            "ratio_goal": THIRD_ORDER_RATIO_GOAL,
            "meets_goal": bool(reuse["ratio"] <= THIRD_ORDER_RATIO_GOAL),
        },
    }


def _vector_case(n: int, s: Settings, rng: np.random.Generator) -> dict[str, Any]:
    steps = int(min(s.max_vector_block, max(20, s.vector_env_steps // n)))
    actions = list(rng.uniform(-1.0, 1.0, size=(steps, n, 1)).astype(np.float32))

    def make() -> Any:
        return gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point")

    base = make()
    horizon = getattr(base.unwrapped, "max_episode_steps", None)
    t0 = time.perf_counter()
    shielded = shields.VectorBarrierShield(make())
    construct_s = time.perf_counter() - t0
    runners = {
        "env": _Runner(base, actions, s.seed, horizon=horizon),
        "shield": _Runner(shielded, actions, s.seed, horizon=horizon),
    }
    samples = _interleaved(runners, steps, s.repeats, n)

    def figures(clock: str) -> dict[str, float]:
        med = _medians(samples, clock)
        env_us, sh_us = med["env"], med["shield"]
        return {
            "env_us_per_env_step": env_us,
            "shield_us_per_env_step": sh_us,
            "added_us_per_env_step": sh_us - env_us,
            "ratio": sh_us / env_us,
        }

    return {
        "num_envs": n,
        "clock": CLOCK,
        **figures("cpu"),
        "wall": figures("wall"),
        "samples_us": samples,
        "steps_per_block": steps,
        "repeats": s.repeats,
        "shield_construct_s": construct_s,
    }


def run_vector(quick: bool = False, settings: Settings | None = None) -> dict[str, Any]:
    """Vector env vs vector shield per env-step at each N of :data:`VECTOR_SIZES`.

    :param quick: shorten every loop (a smoke run).
    :param settings: the shield's settings (None: its defaults).
    """
    s = settings or (QUICK if quick else FULL)
    rng = np.random.default_rng(s.seed + 1)
    cases = [_vector_case(n, s, rng) for n in VECTOR_SIZES]
    at_goal = next(c for c in cases if c["num_envs"] == VECTOR_GOAL_N)
    return {
        "clock": CLOCK,
        "cases": cases,
        "goal": {
            "num_envs": VECTOR_GOAL_N,
            "added_us_goal": VECTOR_ADDED_GOAL_US,
            "added_us_per_env_step": at_goal["added_us_per_env_step"],
            "meets_goal": bool(at_goal["added_us_per_env_step"] <= VECTOR_ADDED_GOAL_US),
        },
    }


def run(quick: bool = False) -> dict[str, Any]:
    """Both measurements: ``{"single": run_single(...), "vector": run_vector(...)}``.

    :param quick: shorten every loop (a smoke run).
    """
    return {"single": run_single(quick), "vector": run_vector(quick)}


def format_result(result: dict[str, Any]) -> str:
    """A plain-text report of :func:`run`'s result.

    :param result: what :func:`run` returned.
    """
    single, vector = result["single"], result["vector"]
    lines = [
        f"single env ({single['repeats']} blocks of {single['steps_per_block']} steps, medians, "
        f"clock {single['clock']}):",
        f"  Pendulum-v1 {single['pendulum_us_per_step']:8.2f} µs/step",
        f"  unshielded  {single['unshielded_us_per_step']:8.2f} µs/step",
        f"  shielded    {single['shielded_us_per_step']:8.2f} µs/step",
        f"  shielded / Pendulum-v1 {single['ratio_to_pendulum']:6.2f}x  (goal <= "
        f"{single['ratio_goal']}x: {'met' if single['meets_goal'] else 'NOT met'}; wall clock "
        f"{single['wall']['ratio_to_pendulum']:.2f}x); shielded / unshielded "
        f"{single['ratio']:.2f}x",
        f"vector env, µs per env-step (medians, clock {vector['clock']}; wall-clock added µs):",
        f"  {'N':>5} {'env':>9} {'shield':>9} {'added':>9} {'ratio':>7} {'wall added':>11}",
    ]
    for c in vector["cases"]:
        lines.append(
            f"  {c['num_envs']:>5} {c['env_us_per_env_step']:>9.3f} "
            f"{c['shield_us_per_env_step']:>9.3f} {c['added_us_per_env_step']:>9.3f} "
            f"{c['ratio']:>6.2f}x {c['wall']['added_us_per_env_step']:>11.3f}"
        )
    g = vector["goal"]
    lines.append(
        f"  added at N = {g['num_envs']}: {g['added_us_per_env_step']:.3f} µs (goal <= "
        f"{g['added_us_goal']} µs: {'met' if g['meets_goal'] else 'NOT met'})"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """Print the figures of :func:`run`.

    :param argv: the arguments (None: ``sys.argv``).
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter blocks, fewer repeats")
    parser.add_argument("--json", action="store_true", help="print the result dict as JSON")
    args = parser.parse_args(argv)
    result = run(quick=args.quick)
    print(json.dumps(result) if args.json else format_result(result))


if __name__ == "__main__":
    main()
