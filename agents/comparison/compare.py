"""``safe-exo compare``: arms × seeds of PPO, in parallel, with results that are never lost.

Seeds and evaluation episodes follow :class:`agents.comparison.protocol.Protocol`: by default
the reported training seeds 0..9, each evaluated on its own block of 100 episodes (seed ``k``:
env seeds ``10000 + 100·k ..``), the same for every arm; seeds that reach the protocol's tuning
sets are refused.

Files under ``--out DIR``:

- ``settings.json``: the settings that made the folder (:mod:`agents.results_dir`), with
  each
  arm's own ones (:data:`ARM_FIELDS`) under its name; running again with other settings is
  refused, naming them, unless ``--force`` (the old folder is kept under a new name);
- ``runs/<arm>-seed<k>.json``: one run's config, config hash, training figures and history,
  evaluation (and, for ``unshielded``, the evaluation under the shield); written as soon as the
  run ends, after ``models/<arm>-seed<k>.zip`` (the final model);
- ``checkpoints/<arm>-seed<k>/``: periodic model archives and ``resume-<steps>.pkl``, from the
  latest valid of which an interrupted run resumes (:mod:`agents.training.resume`);
  ``tb/<arm>-seed<k>_1/`` (TensorBoard, one
  folder per run, continued on resume);
- ``oracles.json``: the clairvoyant optima of every evaluation episode (each solved once);
  ``anchors.json``: the hand-written PI under the shielded arm's shield on the same episodes
  (:mod:`agents.comparison.anchors`);
- ``summary.json``, ``summary.csv``, ``summary.md``, ``runs.csv`` and ``plots/*.png``, written
  by :func:`agents.comparison.summary.write_summary`, over every finished run in the folder: a
  subset of
  ``--arms`` or ``--seeds`` adds to the summary instead of shrinking it.

A run whose JSON exists with the same config hash is not run again. Every file is replaced
atomically. When stdout is not a terminal, one line per finished run (arm, seed, steps/s,
costs) and a heartbeat every 30 s are printed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents import backends
from agents.comparison.execution import HEARTBEAT_S, execute, print_line
from agents.comparison.finished import finished_runs, reuse_runs
from agents.comparison.options import parse_arms as parse_arms
from agents.comparison.options import parse_seeds as parse_seeds
from agents.errors import CompareError
from agents.training.arms import ARMS, DEFAULT_COST_LIMIT, DEFAULT_PENALTY_LAMBDA, DEPLOY_ARM
from agents.training.curve_settings import CURVE_EVERY
from agents.training.train import RunOutput, RunTask, add_training_options, execute_task

if TYPE_CHECKING:  # the heavy imports are in the functions, so that --help starts fast
    from agents.comparison.oracles import OracleFn
    from agents.training.config import RunConfig

#: The default arms: ``penalty`` and ``penalty_pid`` stay available through ``--arms``.
DEFAULT_ARMS = ("unshielded", "shielded", "ppo_lag", "cppo_pid")
#: The reported training seeds 0..9 and evaluation episodes per run of the protocol
#: (:class:`agents.comparison.protocol.Protocol`'s defaults).
DEFAULT_SEEDS = 10
DEFAULT_EVAL_EPISODES = 100
DEFAULT_OUT = "runs/compare"
#: ``--quick``: two seeds (the fewest with an interval), short runs, fewer evaluation episodes,
#: still inside the protocol's reported sets; the held-out curve every 10k steps.
QUICK = {"seeds": 2, "timesteps": 40_960, "eval_episodes": 5, "curve_every": 10_000}


#: The :class:`RunConfig` fields that belong to one arm; ``settings.json`` records them per arm
#: (with any other field whose value differs between the arms).
ARM_FIELDS = ("penalty_lambda", "cost_limit", "lagrangian", "shield_kwargs")


def _settings(make: Callable[[str, int], RunConfig]) -> dict[str, Any]:
    """The folder's settings: every option that changes a run's figures, and the results' identity.

    Options shared by the arms are recorded once; each arm's own (:data:`ARM_FIELDS`, such as
    the shielded arm's ``shield_kwargs``) under ``arms.<arm>``, for every arm, so that a folder
    cannot be reused with other settings for an arm it does not hold yet.
    """
    from agents.identity import result_identity
    from agents.training.config import SCHEMA

    configs = {arm: make(arm, 0).to_dict() for arm in ARMS}
    first = configs[ARMS[0]]
    varying = {k for k in first for c in configs.values() if c[k] != first[k]}
    own = sorted((set(ARM_FIELDS) | varying) - {"arm"})
    shared = {k: v for k, v in first.items() if k not in own and k not in ("arm", "seed")}
    arms = {arm: {k: c[k] for k in own} for arm, c in configs.items()}
    return {"run_schema": SCHEMA, "identity": result_identity(), **shared, "arms": arms}


def compare(
    arms: Sequence[str] = DEFAULT_ARMS,
    seeds: Sequence[int] | int = DEFAULT_SEEDS,
    *,
    out_dir: str | Path = DEFAULT_OUT,
    timesteps: int | None = None,
    n_envs: int | None = None,
    eval_episodes: int = DEFAULT_EVAL_EPISODES,
    workers: int = 2,
    backend: str = "local",
    address: str | None = None,
    penalty_lambda: float = DEFAULT_PENALTY_LAMBDA,
    cost_limit: float = DEFAULT_COST_LIMIT,
    force: bool = False,
    progress: bool = True,
    hyperparams_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    max_episode_steps: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    checkpoint_freq: int = 25_000,
    curve_every: int = CURVE_EVERY,
    tensorboard: bool = True,
    run_fn: Callable[[RunTask, Any], RunOutput] = execute_task,
    oracle_fn: OracleFn | None = None,
    status: Callable[[str], None] | None = None,
    heartbeat_s: float = HEARTBEAT_S,
    log: Callable[[str], None] = lambda msg: print(msg, file=sys.stderr),
    reuse_from: str | Path | None = None,
) -> dict[str, Any]:
    """Run (or resume) the comparison and write every result file; return the summary.

    :param arms: training arms (see :func:`parse_arms`).
    :param seeds: training seeds or their count (see :func:`parse_seeds`).
    :param out_dir: the output directory (see the module docstring).
    :param timesteps: training env steps per run (None: the YAML's).
    :param n_envs: training envs per run (None: the YAML's).
    :param eval_episodes: evaluation episodes per run, each seed its own block of the
        protocol's reported episodes (``Protocol.eval_episodes_for``).
    :param workers: parallel runs (local processes, or the CPUs of a new local Ray instance).
    :param backend: one of :data:`agents.backends.BACKENDS`.
    :param address: the Ray cluster address (backend ``ray``; None: a local instance).
    :param penalty_lambda: λ of the penalty arm.
    :param cost_limit: ``d`` of ``ppo_lag``, ``cppo_pid`` and ``penalty_pid``, cost per episode.
    :param force: if ``out_dir`` holds results of other settings, keep it under a new name and
        start afresh (else the run is refused).
    :param progress: show progress bars.
    :param hyperparams_path: the YAML file (None: the packaged one).
    :param overrides: PPO keyword arguments replacing the file's.
    :param max_episode_steps: override of the env's time limit.
    :param env_kwargs: keyword arguments of ``gymnasium.make`` for every arm's env.
    :param checkpoint_freq: timesteps between checkpoints (0: final model only, no resume).
    :param curve_every: training env steps between points of the held-out curve (0: none).
    :param tensorboard: write TensorBoard logs.
    :param run_fn: the run function handed to the backend (a top-level function for the
        process and Ray backends).
    :param oracle_fn: the clairvoyant optimum (None: :mod:`agents.comparison.clairvoyant`'s).
    :param status: receives one line per finished run and a heartbeat (None: stdout when it
        is not a terminal, else nothing).
    :param heartbeat_s: seconds between heartbeats.
    :param log: receives the messages for the user (resuming, ...).
    :param reuse_from: another compare folder whose finished runs of the same settings are
        copied in instead of trained again (e.g. the d = 0 folder for a ``--cost-limit 25``
        one: the arms without a cost limit are the same runs), with its optima and anchors.
    :return: the summary (see :mod:`agents.comparison.summary`), as written to ``summary.json``.
    :raises AgentInputError: bad options, seeds outside the protocol's reported ones
        (:class:`~agents.comparison.protocol.ProtocolError`), or ``out_dir`` unusable or holding
        results of other settings (nothing written then).
    :raises CompareError: if some runs failed (the others are saved).
    """
    from dataclasses import replace

    from agents.comparison.anchors import pi_anchor
    from agents.comparison.oracles import oracle_returns
    from agents.comparison.protocol import Protocol, ProtocolError
    from agents.comparison.summary import summarize, write_summary
    from agents.results_dir import prepare
    from agents.training.config import make_run_config

    arms = parse_arms(arms)
    seeds = parse_seeds(seeds)
    backends.check_workers(workers)
    out = Path(out_dir)
    options = dict(
        timesteps=timesteps,
        n_envs=n_envs,
        eval_episodes=eval_episodes,
        penalty_lambda=penalty_lambda,
        cost_limit=cost_limit,
        hyperparams_path=hyperparams_path,
        overrides=overrides,
        max_episode_steps=max_episode_steps,
        env_kwargs=env_kwargs,
    )

    resolved_envs = make_run_config("unshielded", 0, **options).n_envs

    def protocol(largest: int) -> Protocol:
        """The protocol whose reported seeds run up to ``largest``; a seed's episodes are the
        block of its index, whatever the other seeds, so runs of other invocations pair.

        :param largest: the largest reported seed.
        :return: the protocol.
        :raises ProtocolError: if the reported sets would reach the tuning ones.
        """
        return Protocol(
            n_train_seeds=largest + 1,
            eval_episodes_per_run=int(eval_episodes),
            n_envs=resolved_envs,
        )

    try:  # refuse seeds that reach the tuning sets, before any work
        protocol(max(seeds))
    except ProtocolError as exc:
        raise ProtocolError(
            f"--seeds {seeds}: the reported seeds must stay clear of the protocol's tuning "
            f"seeds and episodes ({exc})"
        ) from exc

    def make(arm: str, seed: int) -> RunConfig:
        sets = protocol(seed)
        config = make_run_config(
            arm, seed, eval_seed_base=sets.eval_episodes_for(seed)[0], **options
        )
        return replace(config, curve=sets.curve(curve_every))

    configs = [make(arm, seed) for arm in arms for seed in seeds]
    moved = prepare(out, _settings(make), force=force)
    if moved is not None:
        log(f"--force: the results made with other settings are kept in {moved}")
    if status is None and not sys.stdout.isatty():
        status = print_line
    if reuse_from is not None:
        copied = reuse_runs(Path(reuse_from), out, make, {c.name for c in configs})
        log(
            f"--reuse-from {reuse_from}: {len(copied)} finished run(s) of the same settings "
            f"copied ({', '.join(copied) or 'none'})"
        )
    results = finished_runs(out, make)
    pending = [c for c in configs if c.name not in results]
    if len(pending) < len(configs):
        done = len(configs) - len(pending)
        log(f"resuming in {out}: {done} of {len(configs)} runs already finished")
    serial = backend == "local" and (workers == 1 or len(pending) <= 1)
    tasks = [
        RunTask(
            config=c,
            checkpoint_dir=str(out / "checkpoints" / c.name),
            checkpoint_freq=checkpoint_freq,
            tensorboard_dir=str(out / "tb") if tensorboard else None,
            progress_bar=progress and serial and status is None,
        )
        for c in pending
    ]
    bar = progress and not serial and bool(tasks) and status is None
    failures = execute(
        tasks, out, results, run_fn, backend, workers, address, bar, status, heartbeat_s
    )
    if failures:
        lines = "; ".join(f"{name}: {type(e).__name__}: {e}" for name, e in failures)
        raise CompareError(f"{len(failures)} run(s) failed (finished ones are saved): {lines}")
    present = [a for a in ARMS if any(r["arm"] == a for r in results.values())]
    ordered = sorted(results.values(), key=lambda r: (ARMS.index(r["arm"]), r["seed"]))
    reported = sorted({r["seed"] for r in ordered})
    episodes = sorted({e for r in ordered for e in r["eval"]["seeds"]})
    solvers = workers if backend == "local" else 1
    oracles = oracle_returns(out, configs[0], oracle_fn, log, seeds=episodes, workers=solvers)
    anchor = pi_anchor(out, [make("shielded", s) for s in reported], log)
    summary = summarize(ordered, present, oracles, anchor, protocol(max(reported)).to_dict())
    summary["protocol"]["seeds_in_summary"] = reported
    summary["config"] = {
        "arms": present,
        "seeds": reported,
        "cost_limit": make("ppo_lag", 0).cost_limit,
        "penalty_lambda": penalty_lambda,
        "configs": {r["name"]: r["config"] for r in ordered},
    }
    write_summary(out, ordered, present, summary)
    return summary


def add_compare_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``safe-exo compare``: arms of PPO (shielded, unshielded, PPO-Lagrangian, ...)
    over seeds.

    :param subparsers: the ``add_subparsers()`` object of the ``safe-exo`` parser.
    :return: the subcommand's parser (its ``handler`` returns the exit status).
    """
    p = subparsers.add_parser(
        "compare",
        help="compare arms of PPO over seeds (resumable; results are never overwritten)",
        description="Train and evaluate every arm × seed of PPO (in parallel), then write "
        "summary.json/.csv/.md (means with Student-t 95% CIs over seeds, pairwise "
        "differences; one seed: no interval), runs.csv and plots to OUT. Seeds and evaluation "
        "episodes follow the protocol: reported seeds 0.., each evaluated on its own block of "
        "episodes from 10000 (tuning uses seeds 1000.. and episodes 20000.., refused here). "
        "OUT records its settings: finished runs with "
        "the same settings are reused, an interrupted run resumes from its last checkpoint, "
        "more arms or seeds add to the summary, and other settings are refused unless --force.",
    )
    p.add_argument(
        "--arms",
        default=",".join(DEFAULT_ARMS),
        help=f"comma-separated from {list(ARMS)}; {DEPLOY_ARM} comes with unshielded "
        f"(default: {','.join(DEFAULT_ARMS)})",
    )
    p.add_argument(
        "--seeds",
        default=None,
        help=f"a count >= 1 ('5' -> seeds 0..4) or a list ('0,3,5'; '7,' for seed 7 alone); "
        f"default {DEFAULT_SEEDS} ({QUICK['seeds']} with --quick); the protocol's tuning seeds "
        "are refused",
    )
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help=f"per run (default: the YAML's; {QUICK['timesteps']} with --quick)",
    )
    p.add_argument("--n-envs", type=int, default=None, help="envs per run (default: the YAML's)")
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        help=f"per run, a block of its own per seed (default {DEFAULT_EVAL_EPISODES}; "
        f"{QUICK['eval_episodes']} with --quick)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"a first look: {QUICK['seeds']} seeds, {QUICK['timesteps']:,} steps per run, "
        f"{QUICK['eval_episodes']} evaluation episodes per run (the last line gives the time "
        "taken)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="parallel runs (local processes, or the CPUs of a new local Ray instance)",
    )
    p.add_argument("--backend", choices=backends.BACKENDS, default="local")
    p.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    p.add_argument("--out", default=None, help=f"default {DEFAULT_OUT} ({DEFAULT_OUT}-quick)")
    p.add_argument(
        "--force",
        action="store_true",
        help="if OUT holds results of other settings, keep it as OUT.old-<time> and start afresh",
    )
    p.add_argument(
        "--reuse-from",
        default=None,
        metavar="DIR",
        help="copy in the finished runs of another compare folder that these settings would "
        "make as they are (same config hash), with its optima, instead of training them "
        "again; e.g. --cost-limit 25 --reuse-from runs/compare trains only the arms with a "
        "cost limit",
    )
    add_training_options(p)
    p.set_defaults(
        handler=_run_compare,
        interrupted="finished runs are saved in OUT/runs and unfinished ones resume from their "
        "last checkpoint: run the same command again",
    )
    return p


def _run_compare(args: argparse.Namespace) -> int:
    quick = bool(getattr(args, "quick", False))
    seeds = args.seeds if args.seeds is not None else (QUICK["seeds"] if quick else DEFAULT_SEEDS)
    timesteps = (
        args.timesteps if args.timesteps is not None else (QUICK["timesteps"] if quick else None)
    )
    episodes = (
        args.eval_episodes
        if args.eval_episodes is not None
        else (QUICK["eval_episodes"] if quick else DEFAULT_EVAL_EPISODES)
    )
    out = args.out if args.out is not None else (DEFAULT_OUT + "-quick" if quick else DEFAULT_OUT)
    curve_every = args.curve_every
    if curve_every is None:
        curve_every = QUICK["curve_every"] if quick else CURVE_EVERY
    try:
        summary = compare(
            args.arms,
            seeds,
            out_dir=out,
            timesteps=timesteps,
            n_envs=args.n_envs,
            eval_episodes=episodes,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            penalty_lambda=args.penalty_lambda,
            cost_limit=args.cost_limit,
            force=args.force,
            progress=not args.no_progress,
            hyperparams_path=args.hyperparams,
            checkpoint_freq=args.checkpoint_freq,
            curve_every=curve_every,
            reuse_from=args.reuse_from,
        )
    except CompareError as exc:
        print(f"safe-exo compare: {exc}", file=sys.stderr)
        return 1
    from agents.comparison.summary import paper_table, text_table

    headers, rows = paper_table(summary)
    sys.stdout.write(text_table(headers, rows))
    sys.stdout.write(f"results: {Path(out) / 'summary.json'} (and .csv, .md, plots/)\n")
    return 0
