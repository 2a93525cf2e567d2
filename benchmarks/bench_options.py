"""Shielded PPO under the shield's options, side by side: what each option costs in return.

Run ``python -m benchmarks.bench_options [--timesteps N] [--seeds K] [--workers W]`` from the
repository root. Every option trains the ``shielded`` arm of ``safe-exo compare`` (the same PPO
settings, ``agents/hyperparams/ppo.yml``, the same seeds) with other ``BarrierShield``
keywords, and evaluates it on compare's evaluation seeds. The loss ratio is the arm's return
over the clairvoyant optimum's inside ``Ω_c`` on the same episodes (1 = the best a certified
policy can do; both returns are negative). Not part of ``python -m benchmarks``: it trains
``len(OPTIONS) × seeds`` PPO runs (minutes).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing as mp
from collections.abc import Sequence
from typing import Any

import numpy as np

#: option name -> (what it is, BarrierShield keywords).
OPTIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "paper_eps0": ("ε̄0 = 1 (the paper's: anywhere in Ω_c)", {"eps0_bound": 1.0}),
    "default": ("ε̄0 = 0 (declared by SafeExo-v0: starts at rest)", {}),
    "band": ("ε̄0 = 0 and the backup band, r = −0.2", {"backup_band_rate": -0.2}),
}


def _run(option: str, seed: int, timesteps: int) -> dict[str, Any]:
    from agents.config import make_run_config
    from agents.train import RunTask, execute_task

    config = make_run_config(
        "shielded", seed, timesteps=timesteps, shield_kwargs=OPTIONS[option][1]
    )
    result = execute_task(RunTask(config=config)).result
    ev = result["eval"]
    return {
        "option": option,
        "seed": seed,
        "eval_seeds": config.eval_seeds,
        "return_mean": ev["return_mean"],
        "violating_steps_total": ev["violating_steps_total"],
        "intervention_rate": ev["intervention_rate"],
        "train_cost_total": result["train"].get("cost_total"),
    }


def run(*, timesteps: int | None = None, seeds: int = 2, workers: int = 2) -> dict[str, Any]:
    """Train and evaluate every option on ``seeds`` seeds.

    :param timesteps: training steps per run (None: the YAML's).
    :param seeds: seeds 0..seeds-1 per option.
    :param workers: worker processes (0: in this process).
    :return: per option: mean return, loss ratio, intervention rate, violations; the optimum.
    """
    from agents.clairvoyant import clairvoyant_returns

    jobs = [(o, s, timesteps) for o in OPTIONS for s in range(seeds)]
    if workers == 0:
        runs = [_run(*job) for job in jobs]
    else:
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            runs = list(pool.map(_run, *zip(*jobs, strict=True)))
    eval_seeds = runs[0]["eval_seeds"]
    best = float(np.mean(clairvoyant_returns({}, eval_seeds, certified=True)))
    table = {}
    for option, (what, kwargs) in OPTIONS.items():
        mine = [r for r in runs if r["option"] == option]
        ret = float(np.mean([r["return_mean"] for r in mine]))
        table[option] = {
            "what": what,
            "shield_kwargs": kwargs,
            "seeds": [r["seed"] for r in mine],
            "return_mean": ret,
            "return_per_seed": [r["return_mean"] for r in mine],
            "loss_ratio": ret / best,
            "intervention_rate": float(np.mean([r["intervention_rate"] for r in mine])),
            "eval_violating_steps": int(sum(r["violating_steps_total"] for r in mine)),
            "train_cost_total": float(sum(r["train_cost_total"] or 0.0 for r in mine)),
        }
    return {"options": table, "clairvoyant_certified_return_mean": best, "eval_seeds": eval_seeds}


def markdown(result: dict[str, Any]) -> str:
    """The table of :func:`run`'s result.

    :param result: what :func:`run` returned.
    """
    lines = [
        "| shielded arm, option | return (mean over seeds) | loss ratio | intervention rate "
        "| eval violating steps | train cost |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for o in result["options"].values():
        lines.append(
            f"| {o['what']} | {o['return_mean']:.2f} | {o['loss_ratio']:.2f} | "
            f"{o['intervention_rate']:.3f} | {o['eval_violating_steps']} | "
            f"{o['train_cost_total']:g} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=None, help="per run (the YAML's)")
    parser.add_argument("--seeds", type=int, default=2, help="seeds per option")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)
    result = run(timesteps=args.timesteps, seeds=args.seeds, workers=args.workers)
    print(json.dumps(result, indent=2) if args.json else markdown(result))


if __name__ == "__main__":
    main()
