"""A hand-written PI tracker, unshielded and under ``BarrierShield``, against the safe optimum.

Issue 10's anchor row: on the evaluation seeds of ``safe-exo compare`` (``EVAL_SEED_BASE + i``,
i = 0..9), the PI tracker of :class:`agents.comparison.anchors.PITracker` (``kp = ki = 10``,
reference clipped at 0.95)
runs once unshielded and once under ``shields.BarrierShield`` with its defaults, and the
certified clairvoyant optimum (:mod:`agents.comparison.clairvoyant`, inside ``Ω_c``, true ``kh``
and the
whole future reference) is solved on the same episodes.

**Loss ratio.** ``SafeExo-v0``'s reward is a negative loss (``r <= 0``), so a return is minus
the episode's tracking loss and the ratio is ``return_policy / return_clairvoyant`` (both
negative): how many times the optimum's loss the policy loses (1 = optimal; larger is worse).
It is the row's ``a / b``. A return counts the env's own reward (``raw_reward`` under the
shield: no intervention penalty).

Usage: ``python -m benchmarks.bench_pi [--quick]`` from the repository root.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from agents.comparison.anchors import PITracker

SUITE = "pi"
#: The shield options measured side by side: name -> (label, BarrierShield keywords or None).
SHIELD_OPTIONS: dict[str, tuple[str, dict[str, Any] | None]] = {
    "unshielded": ("PI, unshielded", None),
    "shielded_paper_eps0": ("PI, BarrierShield(eps0_bound=1): the paper's ε̄0", {"eps0_bound": 1.0}),
    "shielded": ("PI, BarrierShield (defaults: ε̄0 = 0, SafeExo-v0 starts at rest)", {}),
    "shielded_band": (
        "PI, BarrierShield(backup_band_rate=-0.2)",
        {"backup_band_rate": -0.2},
    ),
}
#: Evaluation episodes, as ``safe-exo compare`` runs them by default.
EVAL_EPISODES = 10
QUICK_EPISODES = 3


def run_policy(
    env_kwargs: dict[str, Any],
    seeds: Sequence[int],
    *,
    shielded: bool,
    shield_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run :class:`PITracker` for one episode per seed.

    :param env_kwargs: keyword arguments of ``gymnasium.make("SafeExo-v0", ...)``.
    :param seeds: the env seeds.
    :param shielded: wrap the env in ``BarrierShield``.
    :param shield_kwargs: the shield's keyword arguments (None: its defaults).
    :return: ``returns`` per episode, ``return_mean``, ``violating_steps`` and ``cost``
        (totals over the episodes), ``backup_steps`` and ``backup_rate`` (fraction of steps in
        backup mode; None unshielded) and ``steps``.
    """
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    env = gym.make("SafeExo-v0", **env_kwargs)
    if shielded:
        from shields import BarrierShield

        env = BarrierShield(env, **(shield_kwargs or {}))
    pi = PITracker.for_env(env)
    returns, violating, cost, backup, steps = [], 0, 0.0, 0, 0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        pi.reset()
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, info = env.step(pi(obs))
            done = terminated or truncated
            if shielded:
                backup += bool(info["shield"]["active"])
                r = info["shield"].get("raw_reward", r)
            total += float(r)
            cost += float(info["cost"])
            violating += info["cost"] > 0.0
            steps += 1
        returns.append(total)
    env.close()
    return {
        "returns": returns,
        "return_mean": float(np.mean(returns)),
        "violating_steps": int(violating),
        "cost": cost,
        "backup_steps": backup if shielded else None,
        "backup_rate": backup / steps if shielded else None,
        "steps": steps,
    }


def run(
    quick: bool = False, *, seeds: Sequence[int] | None = None, env_kwargs: dict | None = None
) -> dict[str, Any]:
    """Measure both PI arms and both optima on the same seeds.

    :param quick: 3 evaluation seeds instead of 10.
    :param seeds: the env seeds (None: the first 10 (or 3) of ``safe-exo compare``'s).
    :param env_kwargs: keyword arguments of ``gymnasium.make`` (None: the defaults).
    :return: ``rows`` (:func:`benchmarks.rows.make_row`), the per-arm figures, both optima
        (means, per-episode values, solve seconds) and the seeds.
    """
    from agents.comparison.clairvoyant import solve_episodes
    from agents.training.config import EVAL_SEED_BASE
    from benchmarks.rows import make_row

    env_kwargs = dict(env_kwargs or {})
    if seeds is None:
        n = QUICK_EPISODES if quick else EVAL_EPISODES
        seeds = [EVAL_SEED_BASE + i for i in range(n)]
    seeds = [int(s) for s in seeds]
    arms = {
        name: run_policy(env_kwargs, seeds, shielded=kw is not None, shield_kwargs=kw)
        for name, (_, kw) in SHIELD_OPTIONS.items()
    }
    oracles: dict[str, Any] = {}
    for name, certified in (("clairvoyant", False), ("clairvoyant_certified", True)):
        t0 = time.perf_counter()
        sols = solve_episodes(env_kwargs, seeds, certified=certified)
        oracles[name] = {
            "returns": [s.value for s in sols],
            "eval_return_mean": float(np.mean([s.value for s in sols])),
            "exact": all(s.exact for s in sols),
            "solve_seconds": [s.solve_seconds for s in sols],
            "seconds_total": time.perf_counter() - t0,
        }
    best = oracles["clairvoyant_certified"]["eval_return_mean"]
    rows = []
    for arm, (label, _) in SHIELD_OPTIONS.items():
        a = arms[arm]
        a["loss_ratio"] = a["return_mean"] / best
        backup = "" if a["backup_rate"] is None else f", backup steps {a['backup_rate']:.2%}"
        rows.append(
            make_row(
                SUITE,
                f"{label} vs clairvoyant optimum inside Ω_c: mean return (ratio = loss ratio)",
                (label, a["return_mean"]),
                ("clairvoyant certified", best),
                "return",
                note=f"{a['violating_steps']} violating steps (cost {a['cost']:g}){backup}; "
                f"{len(seeds)} seeds",
            )
        )
    free = oracles["clairvoyant"]
    per_episode = free["solve_seconds"] + oracles["clairvoyant_certified"]["solve_seconds"]
    rows.append(
        make_row(
            SUITE,
            "clairvoyant optimum inside Ω_c vs under the constraints only: mean return",
            ("certified", best),
            ("constraints only", free["eval_return_mean"]),
            "return",
            note=f"solve {np.median(per_episode):.2f} s per episode (median)",
        )
    )
    return {"rows": rows, "seeds": seeds, "arms": arms, "oracles": oracles}


def main() -> None:
    """Print the figures of :func:`run`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 seeds instead of 10")
    args = parser.parse_args()
    print(json.dumps(run(quick=args.quick), indent=2))


if __name__ == "__main__":
    main()
