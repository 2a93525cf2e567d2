"""Train and evaluate one PPO run of one arm: the unit of work of ``safe-exo compare``.

Arms (see :data:`ARMS`): ``unshielded`` (plain PPO), ``shielded`` (PPO on
``BarrierShield(env)`` in training and evaluation), ``penalty`` (PPO on ``r - λ·cost``,
evaluated on the task reward). An unshielded run is also evaluated under the shield
(:data:`DEPLOY_ARM`, "shield at deployment"), at no extra training.

A run is deterministic given its :class:`RunConfig` (seeded envs, ``set_random_seed``, one
torch thread), so the same config gives the same figures in any process or on any Ray worker.
"""

from __future__ import annotations

import argparse
import ast
import functools
import hashlib
import inspect
import json
import sys
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

from agents import metrics
from agents.io import atomic_write_bytes, dumps_json, write_json
from agents.metrics import AgentInputError

ENV_ID = "SafeExo-v0"
ARMS = ("unshielded", "shielded", "penalty")
DEPLOY_ARM = "unshielded_deployed_shielded"
DEFAULT_HYPERPARAMS = Path(__file__).with_name("hyperparams") / "ppo.yml"
DEFAULT_PENALTY_LAMBDA = 10.0
EVAL_SEED_BASE = 10_000
SCHEMA = "safe-exo/run/1"
_NON_PPO_KEYS = ("n_envs", "n_timesteps", "policy")


def parse_policy_kwargs(text: str) -> dict[str, Any]:
    """Parse an rl-zoo ``policy_kwargs`` string such as ``"dict(net_arch=[64, 64])"``.

    Only literals, ``dict(...)`` calls and ``nn.<Activation>`` names are accepted (no eval).
    """
    import torch.nn as nn

    def convert(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, (ast.List, ast.Tuple)):
            return [convert(e) for e in node.elts]
        if isinstance(node, ast.Dict):
            return {convert(k): convert(v) for k, v in zip(node.keys, node.values, strict=True)}
        is_call = isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        if is_call and node.func.id == "dict":
            if node.args:
                raise AgentInputError(f"policy_kwargs: dict() takes keywords only, got {text!r}")
            return {kw.arg: convert(kw.value) for kw in node.keywords}
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            if node.value.id == "nn" and isinstance(getattr(nn, node.attr, None), type):
                return getattr(nn, node.attr)
        raise AgentInputError(
            f"policy_kwargs: unsupported expression {ast.unparse(node)!r} in {text!r}; expected "
            "literals, dict(...) and nn.<Module> names"
        )

    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise AgentInputError(f"policy_kwargs: not a Python expression: {text!r}") from exc
    value = convert(tree.body)
    if not isinstance(value, dict):
        raise AgentInputError(f"policy_kwargs must be a dict expression, got {text!r}")
    return value


def load_hyperparams(path: str | Path | None = None, env_id: str = ENV_ID) -> dict[str, Any]:
    """Read the rl-zoo style block of ``env_id`` from a YAML file (default: the packaged one)."""
    path = Path(path) if path is not None else DEFAULT_HYPERPARAMS
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise AgentInputError(f"hyperparams file {str(path)!r} does not exist") from exc
    if not isinstance(data, dict) or env_id not in data:
        keys = sorted(data) if isinstance(data, dict) else []
        raise AgentInputError(f"hyperparams file {str(path)!r} has no block {env_id!r}: {keys}")
    block = dict(data[env_id])
    from stable_baselines3 import PPO

    allowed = set(inspect.signature(PPO.__init__).parameters) - {"self", "env", "policy"}
    unknown = sorted(set(block) - allowed - set(_NON_PPO_KEYS))
    if unknown:
        raise AgentInputError(
            f"hyperparams {env_id!r} in {str(path)!r}: unknown keys {unknown}; expected "
            f"{sorted(_NON_PPO_KEYS)} or stable_baselines3.PPO arguments"
        )
    return block


@dataclass(frozen=True)
class RunConfig:
    """Everything that determines a run's figures (and nothing that does not, like paths).

    :param arm: one of :data:`ARMS`.
    :param seed: training seed; env ``i`` of the vector env is seeded ``seed + i``.
    :param timesteps: training env steps, summed over envs (rounded up to whole rollouts).
    :param n_envs: parallel training envs (a ``DummyVecEnv``).
    :param eval_episodes: evaluation episodes, on seeds ``eval_seed_base + i``.
    :param penalty_lambda: λ of the penalty arm (None for the other arms).
    :param hyperparams: PPO keyword arguments (``policy`` included, ``policy_kwargs`` parsed).
    :param max_episode_steps: override of the env's time limit (None: the env's own, 1000).
    """

    arm: str
    seed: int
    timesteps: int
    n_envs: int
    hyperparams: Mapping[str, Any]
    eval_episodes: int = 10
    eval_seed_base: int = EVAL_SEED_BASE
    penalty_lambda: float | None = None
    env_id: str = ENV_ID
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    shield_kwargs: Mapping[str, Any] = field(default_factory=dict)
    max_episode_steps: int | None = None

    @property
    def name(self) -> str:
        """``<arm>-seed<k>``: the stem of the run's files."""
        return run_name(self.arm, self.seed)

    @property
    def eval_seeds(self) -> list[int]:
        return [self.eval_seed_base + i for i in range(self.eval_episodes)]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["hyperparams"] = _describe(self.hyperparams)
        return data

    def config_hash(self) -> str:
        """Digest of :meth:`to_dict`, the results schema and :func:`code_fingerprint`.

        Equal hashes mean equal results, so a finished run is reused only if neither its
        options nor the code that produced it (env, shield, training) changed since.
        """
        payload = {"schema": SCHEMA, "code": code_fingerprint(), **self.to_dict()}
        text = json.dumps(payload, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Digest of the sources and data that determine a run's figures, and library versions.

    Covers the env and shield packages (``*.py``, shipped ``*.json``), this module, the
    callbacks and the metrics, plus the versions of numpy, gymnasium, torch and SB3.
    """
    import stable_baselines3
    import torch

    root = Path(__file__).resolve().parents[1]
    files = sorted(
        [p for pkg in ("safe_exo_env", "shields") for p in (root / pkg).rglob("*.py")]
        + [p for pkg in ("safe_exo_env", "shields") for p in (root / pkg).rglob("*.json")]
        + [root / "agents" / name for name in ("train.py", "callbacks.py", "metrics.py")]
    )
    digest = hashlib.sha256()
    for path in files:
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    for module in (np, gym, torch, stable_baselines3):
        digest.update(f"{module.__name__}={module.__version__}\0".encode())
    return digest.hexdigest()[:16]


def _describe(value: Any) -> Any:
    """JSON-able view of hyperparams (an activation class becomes its dotted name)."""
    if isinstance(value, Mapping):
        return {str(k): _describe(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_describe(v) for v in value]
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    return value


def run_name(arm: str, seed: int) -> str:
    return f"{arm}-seed{seed}"


def make_run_config(
    arm: str,
    seed: int,
    *,
    timesteps: int | None = None,
    n_envs: int | None = None,
    eval_episodes: int = 10,
    penalty_lambda: float = DEFAULT_PENALTY_LAMBDA,
    hyperparams_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    max_episode_steps: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    shield_kwargs: Mapping[str, Any] | None = None,
) -> RunConfig:
    """Build a validated :class:`RunConfig` from the YAML hyperparams plus explicit options.

    :param overrides: PPO keyword arguments replacing the file's (e.g. a tiny ``n_steps``).
    """
    if arm not in ARMS:
        raise AgentInputError(f"arm must be one of {list(ARMS)}, got {arm!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise AgentInputError(f"seed must be an int >= 0, got {seed!r}")
    block = load_hyperparams(hyperparams_path)
    block.update(overrides or {})
    timesteps = int(timesteps if timesteps is not None else block.get("n_timesteps", 100_000))
    n_envs = int(n_envs if n_envs is not None else block.get("n_envs", 4))
    counts = {"timesteps": timesteps, "n_envs": n_envs, "eval_episodes": eval_episodes}
    for name, value in counts.items():
        if value < 1:
            raise AgentInputError(f"{name} must be >= 1, got {value!r}")
    if max_episode_steps is not None and max_episode_steps < 1:
        raise AgentInputError(f"max_episode_steps must be >= 1 or None, got {max_episode_steps!r}")
    ppo = {k: v for k, v in block.items() if k not in ("n_envs", "n_timesteps")}
    ppo.setdefault("policy", "MlpPolicy")
    if isinstance(ppo.get("policy_kwargs"), str):
        ppo["policy_kwargs"] = parse_policy_kwargs(ppo["policy_kwargs"])
    lam = None
    if arm == "penalty":
        lam = float(penalty_lambda)
        if not np.isfinite(lam) or lam < 0:
            raise AgentInputError(f"penalty_lambda must be a finite float >= 0, got {lam!r}")
    return RunConfig(
        arm=arm,
        seed=int(seed),
        timesteps=timesteps,
        n_envs=n_envs,
        hyperparams=ppo,
        eval_episodes=int(eval_episodes),
        penalty_lambda=lam,
        env_kwargs=dict(env_kwargs or {}),
        shield_kwargs=dict(shield_kwargs or {}),
        max_episode_steps=max_episode_steps,
    )


def make_env(config: RunConfig, *, shielded: bool, training: bool) -> gym.Env:
    """One env of a run: the base env, the shield if ``shielded``, and for training the
    penalty (penalty arm), :class:`EpisodeSafetyStats` and ``Monitor`` on top."""
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    kwargs = dict(config.env_kwargs)
    if config.max_episode_steps is not None:
        kwargs["max_episode_steps"] = config.max_episode_steps
    env = gym.make(config.env_id, **kwargs)
    if shielded:
        from shields import BarrierShield

        env = BarrierShield(env, **dict(config.shield_kwargs))
    if training:
        from stable_baselines3.common.monitor import Monitor

        from agents.callbacks import EPISODE_KEYS, CostPenalty, EpisodeSafetyStats

        if config.arm == "penalty":
            env = CostPenalty(env, float(config.penalty_lambda or 0.0))
        env = Monitor(EpisodeSafetyStats(env), info_keywords=EPISODE_KEYS)
    return env


def make_train_env(config: RunConfig) -> Any:
    """The training ``DummyVecEnv`` of ``config.n_envs`` envs, seeded ``seed + i``."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    def factory(rank: int) -> Any:
        def build() -> gym.Env:
            env = make_env(config, shielded=config.arm == "shielded", training=True)
            env.action_space.seed(config.seed + rank)
            return env

        return build

    venv = DummyVecEnv([factory(i) for i in range(config.n_envs)])
    venv.seed(config.seed)
    return venv


def evaluate(model: Any, config: RunConfig, *, shielded: bool) -> dict[str, Any]:
    """Deterministic-policy evaluation on ``config.eval_seeds``, one episode per seed.

    The episodes run side by side (one batched ``predict`` per step); each env is reset with
    its own seed, so the figures equal those of running the episodes one after another.
    """
    envs = [make_env(config, shielded=shielded, training=False) for _ in config.eval_seeds]
    try:
        seeds = config.eval_seeds
        obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, seeds, strict=True)])
        logs: list[dict[str, list[Any]]] = [
            {"cost": [], "reward": [], "err": [], "over": []} for _ in envs
        ]
        active = [True] * len(envs)
        while any(active):
            actions, _ = model.predict(obs, deterministic=True)
            for i, env in enumerate(envs):
                if not active[i]:
                    continue
                ob, reward, terminated, truncated, info = env.step(actions[i])
                obs[i] = ob
                log = logs[i]
                log["cost"].append(metrics.step_cost(info))
                log["reward"].append(metrics.task_reward(float(reward), info))
                log["err"].append(float(info["tracking_error"]))
                log["over"].append(metrics.step_overridden(info))
                active[i] = not (terminated or truncated)
    finally:
        for env in envs:
            env.close()
    episodes = [
        metrics.episode_metrics(log["cost"], log["reward"], log["err"], log["over"]) for log in logs
    ]
    result = metrics.aggregate_episodes(episodes)
    result["seeds"] = list(config.eval_seeds)
    result["shielded"] = shielded
    return result


@dataclass(frozen=True)
class RunTask:
    """A run to execute and where its side files go (not part of the config hash)."""

    config: RunConfig
    checkpoint_dir: str | None = None
    checkpoint_freq: int = 0
    tensorboard_dir: str | None = None
    progress_bar: bool = False


@dataclass(frozen=True)
class RunOutput:
    """What a run sends back: its results (JSON-able) and its final model archive."""

    result: dict[str, Any]
    model_zip: bytes


def train_model(task: RunTask, progress_queue: Any = None) -> tuple[Any, dict[str, Any], float]:
    """Train the PPO model of ``task``; return ``(model, training figures, learn wall time)``.

    One torch thread and ``set_random_seed(seed)`` make the run reproducible in any process.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    from agents.callbacks import (
        AtomicCheckpointCallback,
        QueueProgressCallback,
        SafetyLoggerCallback,
    )

    config = task.config
    torch.set_num_threads(1)
    set_random_seed(config.seed)
    venv = make_train_env(config)
    hp = dict(config.hyperparams)
    policy = hp.pop("policy")
    model = PPO(
        policy, venv, seed=config.seed, device="cpu", verbose=0,
        tensorboard_log=task.tensorboard_dir, **hp,
    )  # fmt: skip
    logger_cb = SafetyLoggerCallback()
    callbacks: list[Any] = [logger_cb]
    if task.checkpoint_dir and task.checkpoint_freq > 0:
        callbacks.append(AtomicCheckpointCallback(task.checkpoint_freq, task.checkpoint_dir))
    if progress_queue is not None:
        callbacks.append(QueueProgressCallback(progress_queue, config.name))
    start = time.perf_counter()
    model.learn(
        config.timesteps,
        callback=callbacks,
        progress_bar=task.progress_bar,
        tb_log_name=config.name,
    )
    wall = time.perf_counter() - start
    venv.close()
    return model, logger_cb.summary(), wall


def execute_task(task: RunTask, progress_queue: Any = None) -> RunOutput:
    """Train and evaluate one run; the entry point of every backend (a top-level function)."""
    from agents.io import model_bytes

    config = task.config
    model, train, train_wall = train_model(task, progress_queue)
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
        "code_fingerprint": code_fingerprint(),
        "train": train,
        "eval": evaluation,
        "timing": {
            "train_wall_s": train_wall,
            "train_steps_per_s": train["timesteps"] / train_wall if train_wall > 0 else None,
            "eval_wall_s": eval_wall,
        },
    }
    if deployed is not None:
        result["eval_deployed_shielded"] = deployed
    return RunOutput(result=result, model_zip=model_bytes(model))


def add_train_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``train``: one run of one arm, results in ``--out/<arm>-seed<k>/``."""
    p = subparsers.add_parser("train", help="train and evaluate one PPO run of one arm")
    p.add_argument("--arm", choices=ARMS, default="shielded")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", type=int, default=None, help="default: n_timesteps of the YAML")
    p.add_argument("--n-envs", type=int, default=None, help="default: n_envs of the YAML")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--penalty-lambda", type=float, default=DEFAULT_PENALTY_LAMBDA)
    p.add_argument("--hyperparams", default=None, help="rl-zoo style YAML (default: packaged)")
    p.add_argument("--checkpoint-freq", type=int, default=25_000, help="timesteps; 0: final only")
    p.add_argument("--out", default="runs/train")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_train_command)
    return p


def _train_command(args: argparse.Namespace) -> int:
    config = make_run_config(
        args.arm, args.seed, timesteps=args.timesteps, n_envs=args.n_envs,
        eval_episodes=args.eval_episodes, penalty_lambda=args.penalty_lambda,
        hyperparams_path=args.hyperparams,
    )  # fmt: skip
    run_dir = Path(args.out) / config.name
    task = RunTask(
        config=config, checkpoint_dir=str(run_dir / "checkpoints"),
        checkpoint_freq=args.checkpoint_freq, tensorboard_dir=str(run_dir / "tb"),
        progress_bar=not args.no_progress,
    )  # fmt: skip
    output = execute_task(task)
    atomic_write_bytes(run_dir / "final.zip", output.model_zip)
    result = dict(output.result, model_path="final.zip")
    write_json(run_dir / "result.json", result)
    brief = {
        "arm": config.arm,
        "seed": config.seed,
        "train": {k: v for k, v in result["train"].items() if not isinstance(v, list)},
        "eval": {k: v for k, v in result["eval"].items() if k != "per_episode"},
    }
    sys.stdout.write(dumps_json(brief))
    sys.stdout.write(f"results: {run_dir / 'result.json'}\n")
    return 0
