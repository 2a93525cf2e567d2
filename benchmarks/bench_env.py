"""Step cost of SafeExo-v0, side by side with Pendulum-v1 and with its native vector env.

Claims checked here (measured in the same run, min over interleaved rounds, so that load from
other processes hits every candidate alike):

* one ``SafeExo-v0`` step through ``gymnasium.make`` costs no more than one ``Pendulum-v1``
  step through ``gymnasium.make`` (ratio ``<= 1``);
* the native vector env at ``N = 64`` is at least 10x cheaper per env-step than the single env,
  both run as in training: 1000-step episodes, the single env reset by the loop when one
  ends, the vector env autoresetting. The steady-state ratio (no episode end on either side)
  is printed beside it.

All steps here violate nothing (action 0.5): each is settled from its two ends. A step that ends
within about 2 % of a limit has its sub-samples computed, a slower path, also timed: "near the
limit" (the single env held at y ≈ 0.99, every step on that path) and "violating" (the action
1.0 drives y towards 1.2, past the limit, for most of each episode).

Usage: ``python -m benchmarks.bench_env [--quick]``.
"""

from __future__ import annotations

import argparse
import timeit
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

_NEVER = 10**9  # a TimeLimit that never fires while timing pure steps


def _single_stepper(
    env_id: str, action_value: float = 0.5, options: dict | None = None, **kwargs
) -> Callable[[], None]:
    env = gym.make(env_id, max_episode_steps=_NEVER, **kwargs)
    env.reset(seed=0, options=options)
    action = np.array([action_value], dtype=np.float32)
    step = env.step
    for _ in range(300):  # past the transient
        step(action)
    return lambda: step(action)


def _single_with_resets(action_value: float = 0.5) -> Callable[[], None]:
    """The single env as a trainer runs it: 1000-step episodes, reset when one ends."""
    env = gym.make("SafeExo-v0")
    env.reset(seed=0)
    action = np.array([action_value], dtype=np.float32)
    step, reset = env.step, env.reset

    def run() -> None:
        _, _, term, trunc, _ = step(action)
        if term or trunc:
            reset()

    return run


def _vector_stepper(n: int, *, episodes: bool = True, action: float = 0.5) -> Callable[[], None]:
    # 1000-step episodes with NEXT_STEP autoreset, or one endless episode.
    limit = {} if episodes else {"max_episode_steps": None}
    venv = gym.make_vec("SafeExo-v0", num_envs=n, **limit)
    venv.reset(seed=0)
    actions = np.full((n, 1), action, dtype=np.float32)
    step = venv.step
    return lambda: step(actions)


def _measure(fns: dict[str, tuple[Callable[[], None], int]], rounds: int) -> dict[str, float]:
    """µs per call of each ``fn`` (``number`` calls per round), min over interleaved rounds."""
    best = {k: float("inf") for k in fns}
    for _ in range(rounds):
        for key, (fn, number) in fns.items():
            best[key] = min(best[key], timeit.timeit(fn, number=number) / number * 1e6)
    return best


def run(quick: bool = False) -> dict:
    """Measure and return the figures (µs and ratios); ``quick`` shortens every loop.

    :param quick: shorten every loop (a smoke run).
    """
    steps = 2_000 if quick else 20_000
    rounds = 3 if quick else 7
    sizes = (1, 8, 64, 512)
    fns: dict[str, tuple[Callable[[], None], int]] = {
        "pendulum": (_single_stepper("Pendulum-v1"), steps),
        "safeexo": (_single_stepper("SafeExo-v0"), steps),
        "safeexo_with_resets": (_single_with_resets(), steps),
        # u = 0.99 at kh = 12: y settles at 0.99, inside the limit, within 2 % of it.
        "safeexo_near_limit": (_single_stepper("SafeExo-v0", 0.99 / 1.2, {"kh": 12.0}), steps),
    }
    raw = gym.make("SafeExo-v0").unwrapped
    raw.reset(seed=0)
    action = np.array([0.5], dtype=np.float32)
    fns["safeexo_raw"] = (lambda: raw.step(action), steps)
    for n in sizes:
        number = max(200, 4 * steps // n)
        fns[f"vector_{n}"] = (_vector_stepper(n), number)
        fns[f"vector_steady_{n}"] = (_vector_stepper(n, episodes=False), number)
    # Full force (u = ū): y -> 1.2 > 1, so most batches hold violating sub-envs (slow path).
    fns["vector_violating_64"] = (_vector_stepper(64, action=1.0), max(200, 4 * steps // 64))
    fns["safeexo_violating"] = (_single_with_resets(1.0), steps)
    us = _measure(fns, rounds)
    reset_env = gym.make("SafeExo-v0")
    reset_us = min(timeit.repeat(lambda: reset_env.reset(), number=20, repeat=rounds)) / 20 * 1e6
    single, single_ep = us["safeexo"], us["safeexo_with_resets"]
    vector = {
        n: {
            "us_per_step": us[f"vector_{n}"],
            "us_per_env_step": us[f"vector_{n}"] / n,
            "us_per_env_step_steady": us[f"vector_steady_{n}"] / n,
            "speedup_vs_single": single_ep / (us[f"vector_{n}"] / n),
            "speedup_vs_single_steady": single / (us[f"vector_steady_{n}"] / n),
        }
        for n in sizes
    }
    return {
        "pendulum_us": us["pendulum"],
        "safeexo_us": single,
        "safeexo_raw_us": us["safeexo_raw"],
        "safeexo_with_resets_us": single_ep,
        "safeexo_reset_us": reset_us,
        "safeexo_near_limit_us": us["safeexo_near_limit"],
        "step_ratio_vs_pendulum": single / us["pendulum"],
        "vector": vector,
        "vector_violating_64_us_per_env_step": us["vector_violating_64"] / 64,
        "safeexo_violating_us": us["safeexo_violating"],
        "vector_violating_64_speedup": us["safeexo_violating"] / (us["vector_violating_64"] / 64),
        "claims": {
            "step_no_dearer_than_pendulum": single <= us["pendulum"],
            "vector64_at_least_10x": vector[64]["speedup_vs_single"] >= 10.0,
        },
    }


def main() -> None:
    """Print the figures of :func:`run`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short loops (a smoke run)")
    res = run(quick=parser.parse_args().quick)
    print("single env, one step through gymnasium.make (no episode ends while timing)")
    print(f"  {'Pendulum-v1':<34}{res['pendulum_us']:9.2f} µs")
    print(
        f"  {'SafeExo-v0':<34}{res['safeexo_us']:9.2f} µs"
        f"   ratio to Pendulum {res['step_ratio_vs_pendulum']:.2f}"
    )
    print(f"  {'SafeExo-v0 unwrapped':<34}{res['safeexo_raw_us']:9.2f} µs")
    print(f"  {'SafeExo-v0 near the limit':<34}{res['safeexo_near_limit_us']:9.2f} µs")
    print(
        f"  {'SafeExo-v0 with 1000-step episodes':<34}{res['safeexo_with_resets_us']:9.2f} µs"
        f"   (one reset: {res['safeexo_reset_us']:.0f} µs)"
    )
    print("native vector env, per env-step (x single: the single env run the same way)")
    print(
        f"  {'N':>5} {'µs/step':>9} {'µs/env-step':>12} {'x single':>9}"
        f" {'steady µs/env-step':>19} {'x single':>9}"
    )
    for n, v in res["vector"].items():
        print(
            f"  {n:>5} {v['us_per_step']:>9.2f} {v['us_per_env_step']:>12.3f} "
            f"{v['speedup_vs_single']:>9.1f} {v['us_per_env_step_steady']:>19.3f} "
            f"{v['speedup_vs_single_steady']:>9.1f}"
        )
    print(
        f"  N = 64, most batches violating (action 1.0): "
        f"{res['vector_violating_64_us_per_env_step']:.3f} µs/env-step, single env "
        f"{res['safeexo_violating_us']:.2f} µs: x{res['vector_violating_64_speedup']:.1f}"
    )
    for claim, ok in res["claims"].items():
        print(f"{claim}: {'yes' if ok else 'NO'}")


if __name__ == "__main__":
    main()
