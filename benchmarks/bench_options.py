"""Shield and learner options under PPO, side by side: what each option costs in return.

Run ``python -m benchmarks.bench_options [--timesteps N] [--seeds K] [--workers W] [--out DIR]``
from the repository root. Every option trains an arm of ``safe-exo compare`` (the same PPO
settings, ``agents/hyperparams/ppo.yml``) with other ``BarrierShield`` or env keywords. It is a
tuning command, so it follows the protocol (:class:`agents.comparison.protocol.Protocol`): it
trains on the tuning seeds ``1000..1000+K−1`` and evaluates on the tuning episodes ``20000..``
(``--eval-episodes`` of them), and refuses (:func:`agents.comparison.protocol.
check_tuning_seeds`) any seed or episode that a comparison reports. The loss ratio is the arm's
return over the clairvoyant optimum's inside ``Ω_c`` on the same episodes (both returns are
negative; that optimum knows the true stiffness and the whole reference, an upper bound no
causal policy reaches). With ``--out`` every finished run is kept as JSON
and reused while its config hash (its settings, the results version and the library versions,
:meth:`agents.training.config.RunConfig.config_hash`) is unchanged, so an interrupted table
resumes. Not
part of ``python -m benchmarks``: it trains ``len(OPTIONS) × seeds`` PPO runs (minutes).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import json
import multiprocessing as mp
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.comparison.protocol import Protocol, check_tuning_seeds
from agents.errors import AgentInputError
from agents.training.curve_settings import CurveSettings
from agents.verification.targets import ARM_SHIELD_KWARGS, BACKUP_BAND_RATE


@dataclass(frozen=True)
class Option:
    """One row of the table.

    :param arm: the arm of ``safe-exo compare`` it trains.
    :param what: the row's label.
    :param shield_kwargs: ``BarrierShield`` keywords replacing the YAML's (None: the YAML's, the
        shielded arm's, which is also what an unshielded row is deployed under, as in compare).
    :param env_kwargs: ``gymnasium.make`` keywords.
    :param overrides: PPO keywords replacing the YAML's (hyperparameter candidates).
    :param timesteps: training steps per run (None: the table's default).
    """

    arm: str
    what: str
    shield_kwargs: dict[str, Any] | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    overrides: dict[str, Any] = field(default_factory=dict)
    timesteps: int | None = None


_OBSERVE = {"observe_shield": ["B_hat", "mode"]}
_BAND = {"backup_band_rate": BACKUP_BAND_RATE}
_R = f"r = {BACKUP_BAND_RATE:g}".replace("-", "−")
#: The shielded arm's (agents/hyperparams/ppo.yml): the band, and the switch threshold B̄ as
#: high as the sampled-data margin allows (the shield uses min(B̄, −m)).
_ARM = ARM_SHIELD_KWARGS
_CORRECTION = {"correction_penalty": 0.1}
_HISTORY = {"history": 4}
_PAPER_BOUND = {"output_slab": False}
#: option name -> the row.
OPTIONS: dict[str, Option] = {
    "unshielded": Option("unshielded", "unshielded PPO"),
    "paper": Option(
        "shielded", "the paper's shield: ε̄0 = 1, bound (35)", {"eps0_bound": 1.0, **_PAPER_BOUND}
    ),
    "eps0_rest": Option("shielded", "ε̄0 = 0 (SafeExo-v0 starts at rest), bound (35)", _PAPER_BOUND),
    "slab": Option(
        "shielded", "ε̄0 = 0, bound narrowed by the output (BarrierShield's default)", {}
    ),
    "band": Option("shielded", f"default + backup band {_R}", _BAND),
    "observe": Option("shielded", "default + observe B̂ and the mode", _OBSERVE),
    "correction": Option(
        "shielded", "default + correction penalty 0.1 per unit of correction", _CORRECTION
    ),
    "history": Option("shielded", "default + history H = 4", {}, _HISTORY),
    "band_0.1": Option("shielded", "default + backup band r = −0.1", {"backup_band_rate": -0.1}),
    "band_0.3": Option("shielded", "default + backup band r = −0.3", {"backup_band_rate": -0.3}),
    "band_observe": Option(
        "shielded", f"band {_R} + observe B̂ and the mode", {**_BAND, **_OBSERVE}
    ),
    "band_observe_filters": Option(
        "shielded",
        f"band {_R} + observe B̂, the mode and the filter state θ",
        {**_BAND, "observe_shield": ["B_hat", "mode", "filters"]},
    ),
    "band_hysteresis": Option(
        "shielded",
        f"band {_R} + B̄ = −0.01, B_ = −0.011 (hysteresis 0.001 instead of 0.01)",
        {**_BAND, "b_lower": -0.011},
    ),
    "band_thresholds_narrow": Option(
        "shielded",
        f"band {_R} + B̄ = 0, B_ = −0.001 (used: B̄ = −m, hysteresis 0.001)",
        {**_BAND, "b_upper": 0.0, "b_lower": -0.001},
    ),
    "band_thresholds": Option(
        "shielded",
        "the shielded arm's (the YAML's shield_kwargs; used: B̄ = −m = −0.005)",
        _ARM,
    ),
    # The shield's candidates under the protocol (issue 19; with the band_thresholds row):
    # the same threshold without the band, and with a band half as steep.
    "thresholds": Option(
        "shielded",
        "no band, B̄ = 0, B_ = −0.01 (used: B̄ = −m = −0.005)",
        {"b_upper": 0.0, "b_lower": -0.01},
    ),
    "band_0.1_thresholds": Option(
        "shielded",
        "band r = −0.1, B̄ = 0, B_ = −0.01 (used: B̄ = −m = −0.005)",
        {"backup_band_rate": -0.1, "b_upper": 0.0, "b_lower": -0.01},
    ),
}


#: The protocol whose reported sets no tuning run may touch (compare's defaults).
PROTOCOL = Protocol()
#: Evaluation episodes per tuning run, from the protocol's tuning episodes.
TUNING_EPISODES = 20


def tuning_seeds(count: int) -> list[int]:
    """The first ``count`` training seeds from the protocol's tuning start.

    :param count: seeds per row, >= 1.
    :return: ``1000, 1001, ...``.
    :raises AgentInputError: for a count < 1.
    """
    if count < 1:
        raise AgentInputError(f"seeds must be >= 1, got {count!r}")
    return list(range(PROTOCOL.tuning_seed_start, PROTOCOL.tuning_seed_start + count))


def _config(
    opt: Option,
    seed: int,
    timesteps: int | None,
    eval_seed_base: int | None = None,
    eval_episodes: int = TUNING_EPISODES,
) -> Any:
    """The run of a row, refused if it reaches a reported seed or episode.

    :raises ProtocolError: for a training seed or an evaluation episode the protocol reports.
    """
    from agents.training.config import make_run_config

    base = PROTOCOL.tuning_episode_start if eval_seed_base is None else eval_seed_base
    config = make_run_config(
        opt.arm,
        seed,
        timesteps=opt.timesteps or timesteps,
        eval_episodes=eval_episodes,
        eval_seed_base=base,
        shield_kwargs=opt.shield_kwargs,
        env_kwargs=opt.env_kwargs,
        overrides=opt.overrides,
    )
    check_tuning_seeds(PROTOCOL, [config.seed], config.eval_seeds, n_envs=config.n_envs)
    # A row is judged on its final evaluation only, so it skips the held-out curve's episodes.
    return dataclasses.replace(config, curve=CurveSettings(every=0))


def _run(
    option: str,
    seed: int,
    timesteps: int | None,
    out: str | None = None,
    table: dict[str, Option] | None = None,
    eval_seed_base: int | None = None,
    eval_episodes: int = TUNING_EPISODES,
) -> dict[str, Any]:
    from agents.training.train import RunTask, execute_task
    from shields.fileio import read_json, write_json

    config = _config((table or OPTIONS)[option], seed, timesteps, eval_seed_base, eval_episodes)
    path = None if out is None else Path(out) / f"{option}-seed{seed}.json"
    if path is not None and path.exists():
        kept = read_json(path)
        if kept.get("config_hash") == config.config_hash():
            return kept["row"]
    result = execute_task(RunTask(config=config)).result
    ev = result["eval"]
    row = {
        "option": option,
        "seed": seed,
        "eval_seeds": config.eval_seeds,
        "return_mean": ev["return_mean"],
        "violating_steps_total": ev["violating_steps_total"],
        "cost_mean": ev["cost_mean"],
        "intervention_rate": ev.get("intervention_rate") or 0.0,
        "train_cost_total": result["train"].get("cost_total"),
    }
    if path is not None:
        write_json(path, {"config_hash": config.config_hash(), "row": row})
    return row


def run(
    *,
    timesteps: int | None = None,
    seeds: int = 2,
    workers: int = 2,
    out: str | Path | None = None,
    options: Sequence[str] | None = None,
    table: dict[str, Option] | None = None,
    eval_seed_base: int | None = None,
    eval_episodes: int = TUNING_EPISODES,
) -> dict[str, Any]:
    """Train and evaluate every option on ``seeds`` tuning seeds.

    :param timesteps: training steps per run (None: the YAML's).
    :param seeds: the first ``seeds`` tuning seeds (:func:`tuning_seeds`) per option.
    :param workers: worker processes (0: in this process).
    :param out: a folder keeping every finished run (None: keep nothing).
    :param options: the rows to run (None: all of ``table``).
    :param table: the rows to choose from (None: :data:`OPTIONS`).
    :param eval_seed_base: the first evaluation episode (None: the protocol's first tuning
        episode, 20000).
    :param eval_episodes: evaluation episodes per run.
    :return: per option: mean return, loss ratio, intervention rate, violations; the optimum.
    :raises AgentInputError: for an option not in ``table``; a
        :class:`~agents.comparison.protocol.ProtocolError` for a reported seed or episode,
        before any training.
    """
    from agents.comparison.clairvoyant import clairvoyant_returns

    rows = OPTIONS if table is None else table
    names = list(rows) if options is None else list(options)
    unknown = [n for n in names if n not in rows]
    if unknown:
        raise AgentInputError(f"options: unknown {unknown}; choose from {list(rows)}")
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    folder = None if out is None else str(out)
    train_seeds = tuning_seeds(seeds)
    for o in names:  # refuse a reported seed or episode before any training
        for s in train_seeds:
            _config(rows[o], s, timesteps, eval_seed_base, eval_episodes)
    jobs = [
        (o, s, timesteps, folder, rows, eval_seed_base, eval_episodes)
        for o in names
        for s in train_seeds
    ]
    if workers == 0:
        runs = [_run(*job) for job in jobs]
    else:
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            runs = list(pool.map(_run, *zip(*jobs, strict=True)))
    eval_seeds = runs[0]["eval_seeds"]
    best = float(np.mean(clairvoyant_returns({}, eval_seeds, certified=True)))
    table = {}
    for option in names:
        opt = rows[option]
        mine = [r for r in runs if r["option"] == option]
        ret = float(np.mean([r["return_mean"] for r in mine]))
        table[option] = {
            "arm": opt.arm,
            "what": opt.what,
            "shield_kwargs": opt.shield_kwargs,
            "env_kwargs": opt.env_kwargs,
            "overrides": opt.overrides,
            "seeds": [r["seed"] for r in mine],
            "return_mean": ret,
            "return_per_seed": [r["return_mean"] for r in mine],
            "loss_ratio": ret / best,
            "intervention_rate": float(np.mean([r["intervention_rate"] for r in mine])),
            "eval_violating_steps": int(sum(r["violating_steps_total"] for r in mine)),
            # per evaluation episode, mean over seeds (runs kept before this key: None)
            "eval_cost_mean": _mean_or_none([r.get("cost_mean") for r in mine]),
            "train_cost_total": float(sum(r["train_cost_total"] or 0.0 for r in mine)),
        }
    return {"options": table, "clairvoyant_certified_return_mean": best, "eval_seeds": eval_seeds}


def _mean_or_none(values: Sequence[float | None]) -> float | None:
    return None if any(v is None for v in values) else float(np.mean(values))


def markdown(result: dict[str, Any]) -> str:
    """The table of :func:`run`'s result.

    :param result: what :func:`run` returned.
    """
    lines = [
        "| arm | option | return (mean over seeds) | loss ratio | intervention rate "
        "| eval violating steps | eval cost per episode | train cost |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for o in result["options"].values():
        cost = o.get("eval_cost_mean")
        lines.append(
            f"| {o['arm']} | {o['what']} | {o['return_mean']:.2f} | {o['loss_ratio']:.2f} | "
            f"{o['intervention_rate']:.3f} | {o['eval_violating_steps']} | "
            f"{'n/a' if cost is None else f'{cost:.2f}'} | {o['train_cost_total']:g} |"
        )
    return "\n".join(lines)


def main(
    argv: Sequence[str] | None = None,
    *,
    table: dict[str, Option] | None = None,
    eval_seed_base: int | None = None,
    description: str | None = None,
) -> None:
    """The command line of this table, or of another table of rows (:mod:`benchmarks.tune_ppo`).

    :param argv: the arguments (None: ``sys.argv``).
    :param table: the rows (None: :data:`OPTIONS`).
    :param eval_seed_base: the first evaluation episode (None: the protocol's tuning one).
    :param description: the ``--help`` text (None: this module's first line).
    """
    rows = OPTIONS if table is None else table
    parser = argparse.ArgumentParser(description=description or __doc__.splitlines()[0])
    parser.add_argument(
        "--timesteps", type=int, default=None, help="per run (the row's, else the YAML's)"
    )
    parser.add_argument(
        "--seeds", type=int, default=2, help="tuning seeds per row (1000, 1001, ...)"
    )
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--out", default=None, help="keep finished runs here (resumable)")
    parser.add_argument("--options", default=None, help=f"comma-separated from {list(rows)}")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument(
        "--eval-seed-base",
        type=int,
        default=eval_seed_base,
        help="first env seed of the evaluation episodes (default: the protocol's tuning "
        f"episodes, {PROTOCOL.tuning_episode_start}; a reported episode is refused)",
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=TUNING_EPISODES,
        help=f"evaluation episodes per run (default {TUNING_EPISODES})",
    )
    args = parser.parse_args(argv)
    if args.eval_seed_base is not None and args.eval_seed_base < 0:
        parser.error(f"--eval-seed-base must be >= 0, got {args.eval_seed_base}")
    chosen = None if args.options is None else [o for o in args.options.split(",") if o]
    try:
        result = run(
            timesteps=args.timesteps,
            seeds=args.seeds,
            workers=args.workers,
            out=args.out,
            options=chosen,
            table=rows,
            eval_seed_base=args.eval_seed_base,
            eval_episodes=args.eval_episodes,
        )
    except AgentInputError as exc:
        parser.error(str(exc))
    print(json.dumps(result, indent=2) if args.json else markdown(result))


if __name__ == "__main__":
    main()
