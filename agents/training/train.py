"""Train and evaluate one PPO run of one arm: the unit of work of ``safe-exo compare``, and the
``safe-exo train`` command.

A run is deterministic given its :class:`~agents.training.config.RunConfig` (seeded envs,
``set_random_seed``, one torch thread), so the same config gives the same figures in any
process or on any Ray worker.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.training.arms import ARMS, COST_CRITIC_ARMS, DEFAULT_COST_LIMIT, DEFAULT_PENALTY_LAMBDA
from agents.training.curve_settings import CURVE_EVERY

if TYPE_CHECKING:  # the heavy imports are in the functions, so that --help starts fast
    from agents.training.config import RunConfig


def rounded_steps(config: RunConfig) -> int:
    """The steps SB3 will take: ``timesteps`` rounded up to whole rollouts (SB3's n_steps
    default is 2048).

    :param config: the run's configuration.
    """
    per_rollout = int(config.hyperparams.get("n_steps", 2048)) * config.n_envs
    return math.ceil(config.timesteps / per_rollout) * per_rollout


@dataclass(frozen=True)
class RunTask:
    """A run to execute and where its side files go (not part of the config hash).

    :param config: the run.
    :param checkpoint_dir: where periodic checkpoints go (None: none).
    :param checkpoint_freq: timesteps between checkpoints (0: none).
    :param tensorboard_dir: TensorBoard log directory (None: no logs).
    :param progress_bar: show the run's progress (:mod:`agents.progress`: a bar on a terminal,
        else lines with a heartbeat).
    """

    config: RunConfig
    checkpoint_dir: str | None = None
    checkpoint_freq: int = 0
    tensorboard_dir: str | None = None
    progress_bar: bool = False


@dataclass(frozen=True)
class RunOutput:
    """What a run sends back: its results (JSON-able) and its final model archive.

    :param result: the run's results file contents.
    :param model_zip: the SB3 archive of the final model.
    """

    result: dict[str, Any]
    model_zip: bytes


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def train_model(
    task: RunTask,
    progress_queue: Any = None,
    extra_callbacks: Sequence[Any] = (),
    log: Callable[[str], None] = _stderr,
) -> tuple[Any, dict[str, Any], float]:
    """Train the PPO model of ``task``, resuming from its checkpoint if there is one.

    One torch thread and ``set_random_seed(seed)`` make the run reproducible in any process.
    With ``task.checkpoint_dir`` and ``task.checkpoint_freq``, a resumable checkpoint
    (:mod:`agents.training.resume`) is written every ``checkpoint_freq`` steps, and a run started
    again
    with the same config continues from the last one instead of step 0.

    :param task: the run and its side files.
    :param progress_queue: a queue that receives ``(run name, timesteps)`` after each rollout
        (None: no reports).
    :param extra_callbacks: further SB3 callbacks (not checkpointed).
    :param log: receives the line that says what a resumed run resumes, before it starts.
    :return: ``(model, training figures, wall time of learn)``; the figures are
        :meth:`agents.training.callbacks.SafetyLoggerCallback.summary`, plus ``resumed_from`` (the
        steps of the checkpoint it started from, 0 for none), ``eval_curve`` (the held-out
        curve and λ over time, :mod:`agents.training.eval_curve`; with ``config.curve.every``
        > 0) and, for the arms with a multiplier (``penalty_pid``, ``ppo_lag``, ``cppo_pid``),
        ``lagrangian``: ``cost_limit``, ``final_lambda`` and ``history`` (one
        ``{"timesteps", "lambda", "episode_cost"}`` per update).
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    from agents.progress import Progress
    from agents.training import resume
    from agents.training.callbacks import (
        AtomicCheckpointCallback,
        QueueProgressCallback,
        SafetyLoggerCallback,
    )
    from agents.training.config import ppo_arguments
    from agents.training.envs import make_train_env
    from agents.training.lagrangian import penalty_callback
    from agents.training.vec_wrappers import VecCostPenalty, find_wrapper

    config = task.config
    torch.set_num_threads(1)
    set_random_seed(config.seed)
    venv = make_train_env(config)
    policy, hp = ppo_arguments(config.hyperparams)
    common = {"seed": config.seed, "device": "cpu", "verbose": 0}
    common["tensorboard_log"] = task.tensorboard_dir
    algorithm: Any = PPO
    if config.arm in COST_CRITIC_ARMS:
        from agents.training.ppo_lagrangian import PPOLagrangian, make_ppo_lagrangian

        algorithm = PPOLagrangian
        model = make_ppo_lagrangian(
            config.arm,
            venv,
            cost_limit=float(config.cost_limit or 0.0),
            multiplier_settings=config.lagrangian,
            policy=policy,
            **common,
            **hp,
        )
    else:
        model = PPO(policy, venv, **common, **hp)
    logger_cb = SafetyLoggerCallback()
    stateful: dict[str, Any] = {"safety": logger_cb}
    if config.arm == "penalty_pid":
        stateful["lagrangian"] = penalty_callback(config, venv)
    if config.curve.every > 0:  # the held-out curve (agents.training.eval_curve)
        from agents.training.eval_curve import EvalCurveCallback

        stateful["curve"] = EvalCurveCallback(config)
    if task.checkpoint_dir and task.checkpoint_freq > 0:
        stateful["checkpoints"] = AtomicCheckpointCallback(
            task.checkpoint_freq, task.checkpoint_dir
        )
    callbacks: list[Any] = list(stateful.values())
    resumed_from = 0
    if task.checkpoint_dir and task.checkpoint_freq > 0:
        saver = resume.ResumeCheckpointCallback(
            task.checkpoint_freq, task.checkpoint_dir, config.config_hash(), stateful
        )
        found = resume.latest_checkpoint(task.checkpoint_dir, config.config_hash())
        if found is not None:
            path, state = found
            log(
                f"{config.name}: resuming from its checkpoint at step {state['num_timesteps']:,} "
                f"of {config.timesteps:,} ({path})"
            )
            venv.close()
            model = resume.restore(
                state,
                {**stateful, "resume": saver},
                algorithm=algorithm,
                tensorboard_log=task.tensorboard_dir,
            )
            venv = model.get_env()
            if "lagrangian" in stateful:  # the restored stack has its own penalty wrapper
                stateful["lagrangian"].penalty = find_wrapper(venv, VecCostPenalty)
                stateful["lagrangian"].load_state_dict(state["callbacks"]["lagrangian"])
            resumed_from = int(model.num_timesteps)
        callbacks.append(saver)
    if progress_queue is not None:
        callbacks.append(QueueProgressCallback(progress_queue, config.name))
    progress = Progress(
        config.name,
        rounded_steps(config),
        "steps",
        enabled=task.progress_bar,
        initial=resumed_from,
    )
    callbacks.append(QueueProgressCallback(progress, config.name))
    callbacks.extend(extra_callbacks)
    start = time.perf_counter()
    with progress:
        model.learn(
            max(config.timesteps - resumed_from, 0),
            callback=callbacks,
            tb_log_name=config.name,
            reset_num_timesteps=resumed_from == 0,
        )
    wall = time.perf_counter() - start
    venv.close()
    train = logger_cb.summary()
    if "curve" in stateful:  # its wall time goes to the run's timing (not a figure)
        train["eval_curve"] = stateful["curve"].summary()
        train["eval_curve_wall_s"] = stateful["curve"].wall_s
    train["resumed_from"] = resumed_from
    train["steps_this_session"] = int(model.num_timesteps) - resumed_from
    holder = stateful.get("lagrangian") or (model if config.arm in COST_CRITIC_ARMS else None)
    if holder is not None:  # the penalty_pid callback, or the cost-critic learner itself
        history = holder.history if holder is not model else model.lambda_history
        train["lagrangian"] = {
            "cost_limit": config.cost_limit,
            "final_lambda": float(holder.multiplier.value),
            "history": list(history),
        }
    return model, train, wall


def execute_task(task: RunTask, progress_queue: Any = None) -> RunOutput:
    """Train and evaluate one run; the entry point of every backend (a top-level function).

    :param task: the run and its side files.
    :param progress_queue: see :func:`train_model`.
    :return: the results (config, hash, training figures, evaluation, and for the unshielded
        arm the evaluation under the shield) and the final model.
    """
    from agents.identity import result_identity
    from agents.io import model_bytes
    from agents.training.config import SCHEMA
    from agents.training.evaluation import evaluate

    config = task.config
    model, train, train_wall = train_model(task, progress_queue)
    curve_wall = train.pop("eval_curve_wall_s", None)
    start = time.perf_counter()
    evaluation = evaluate(model, config, shielded=config.arm == "shielded")
    deployed = evaluate(model, config, shielded=True) if config.arm == "unshielded" else None
    eval_wall = time.perf_counter() - start
    result: dict[str, Any] = {
        "schema": SCHEMA,
        "name": config.name,
        "arm": config.arm,
        "seed": config.seed,
        "config": config.to_dict(),
        "config_hash": config.config_hash(),
        "identity": result_identity(),
        "train": train,
        "eval": evaluation,
        "timing": {
            "train_wall_s": train_wall,
            "train_steps_per_s": (
                train["steps_this_session"] / train_wall if train_wall > 0 else None
            ),
            "eval_wall_s": eval_wall,
            "eval_curve_wall_s": curve_wall,  # part of train_wall_s
        },
    }
    if deployed is not None:
        result["eval_deployed_shielded"] = deployed
    return RunOutput(result=result, model_zip=model_bytes(model))


def add_training_options(p: argparse.ArgumentParser) -> None:
    """The options of how a run trains, shared by ``train`` and ``compare``.

    :param p: the subcommand's parser.
    """
    p.add_argument(
        "--penalty-lambda",
        type=float,
        default=DEFAULT_PENALTY_LAMBDA,
        help="λ of the penalty arm: reward r - λ·cost",
    )
    p.add_argument(
        "--cost-limit",
        type=float,
        default=DEFAULT_COST_LIMIT,
        help="d of the arms ppo_lag, cppo_pid and penalty_pid: constraint violations per "
        "1000-step episode, summed over steps (default 0; 25 is OmniSafe's level)",
    )
    p.add_argument("--hyperparams", default=None, help="rl-zoo style YAML (default: packaged)")
    p.add_argument(
        "--checkpoint-freq",
        type=int,
        default=25_000,
        help="timesteps between checkpoints (an interrupted run resumes from the latest); 0: none",
    )
    p.add_argument(
        "--curve-every",
        type=int,
        default=None,
        help="training env steps between points of the held-out evaluation curve (0: none; "
        f"default {CURVE_EVERY:,}; compare --quick takes a shorter one)",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="hide the progress bar and progress lines"
    )


def add_train_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``safe-exo train``: one run of one arm, results in ``--out/<arm>-seed<k>/``.

    :param subparsers: the ``add_subparsers()`` object of the ``safe-exo`` parser.
    :return: the subcommand's parser (its ``handler`` returns the exit status).
    """
    p = subparsers.add_parser(
        "train",
        help="train and evaluate one PPO run of one arm",
        description="Train one PPO run of one arm (unshielded, shielded, ppo_lag, cppo_pid, "
        "penalty or penalty_pid; 'lagrangian' is now penalty_pid) and evaluate it; writes "
        "result.json, final.zip, checkpoints and TensorBoard "
        "logs in OUT/<arm>-seed<k>/, with the settings that made them (settings.json). Started "
        "again with the same options, a run resumes from its last checkpoint, and a finished one "
        "is not run again; other options are refused, naming them, unless --force.",
    )
    p.add_argument(
        "--arm",
        default="shielded",
        help=f"the arm to train, one of {', '.join(ARMS)} (the old name 'lagrangian' is refused, "
        "naming its new one, penalty_pid)",
    )
    p.add_argument("--seed", type=int, default=0, help="training seed, >= 0")
    p.add_argument(
        "--timesteps", type=int, default=None, help="env steps (default: n_timesteps of the YAML)"
    )
    p.add_argument(
        "--n-envs", type=int, default=None, help="parallel training envs (default: the YAML's)"
    )
    p.add_argument(
        "--eval-episodes", type=int, default=10, help="held-out evaluation episodes after training"
    )
    add_training_options(p)
    p.add_argument("--out", default="runs/train", help="results go to OUT/<arm>-seed<k>/")
    p.add_argument(
        "--force",
        action="store_true",
        help="if OUT/<arm>-seed<k> holds a run of other settings, keep it under a new name "
        "(<arm>-seed<k>.old-<time>) and start afresh",
    )
    p.set_defaults(
        handler=_run_train,
        interrupted="the run resumes from its last checkpoint: run the same command again",
    )
    return p


def _run_train(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from agents.identity import result_identity
    from agents.results_dir import prepare
    from agents.training.config import make_run_config
    from agents.training.curve_settings import CurveSettings
    from shields.fileio import atomic_write_bytes, dumps_json, read_json, write_json

    config = make_run_config(
        args.arm,
        args.seed,
        timesteps=args.timesteps,
        n_envs=args.n_envs,
        eval_episodes=args.eval_episodes,
        penalty_lambda=args.penalty_lambda,
        cost_limit=args.cost_limit,
        hyperparams_path=args.hyperparams,
    )
    every = CURVE_EVERY if args.curve_every is None else args.curve_every
    config = replace(config, curve=CurveSettings(every=every))
    run_dir = Path(args.out) / config.name
    # Refuses a folder of other settings before any work: a checkpoint or result of theirs
    # would otherwise be ignored and then overwritten.
    moved = prepare(
        run_dir, {"run": config.to_dict(), "identity": result_identity()}, force=args.force
    )
    if moved is not None:
        sys.stdout.write(f"--force: the run made with other settings is kept in {moved}\n")
    if (run_dir / "result.json").is_file():
        result = read_json(run_dir / "result.json")
        sys.stdout.write(f"{config.name} is finished already (same settings): not run again\n")
    else:
        task = RunTask(
            config=config,
            checkpoint_dir=str(run_dir / "checkpoints"),
            checkpoint_freq=args.checkpoint_freq,
            tensorboard_dir=str(run_dir / "tb"),
            progress_bar=not args.no_progress,
        )
        output = execute_task(task)
        atomic_write_bytes(run_dir / "final.zip", output.model_zip)
        result = dict(output.result, model_path="final.zip")
        write_json(run_dir / "result.json", result)
    brief = {
        "arm": config.arm,
        "seed": config.seed,
        "train": {
            k: v
            for k, v in result["train"].items()
            if not isinstance(v, list) and k != "eval_curve"  # in result.json, not the brief
        },
        "eval": {k: v for k, v in result["eval"].items() if k != "per_episode"},
    }
    sys.stdout.write(dumps_json(brief))
    sys.stdout.write(f"results: {run_dir / 'result.json'}\n")
    return 0
