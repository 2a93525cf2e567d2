"""The configuration of one PPO run: arms, hyperparameters, :class:`RunConfig` and its hash.

The arms are those of :mod:`agents.training.arms` (``unshielded``, ``shielded``, ``ppo_lag``,
``cppo_pid``, ``penalty``, ``penalty_pid``); an unshielded run is also evaluated under the
shielded arm's shield (:data:`DEPLOY_ARM`, "shield at deployment"), at no extra training.

Hyperparameters come from an rl-baselines3-zoo style YAML file (default: the packaged
``hyperparams/ppo.yml``). A :class:`RunConfig` holds everything that determines a run's
figures; its :meth:`RunConfig.config_hash` also covers :func:`agents.identity.result_identity`
(an explicit results version and the library versions), so a stored result is reused only while
both are unchanged.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.errors import AgentInputError
from agents.identity import result_identity
from agents.training.arms import ARMS as ARMS
from agents.training.arms import COST_LIMIT_ARMS, check_arm
from agents.training.arms import DEFAULT_COST_LIMIT as DEFAULT_COST_LIMIT
from agents.training.arms import DEFAULT_PENALTY_LAMBDA as DEFAULT_PENALTY_LAMBDA
from agents.training.arms import DEPLOY_ARM as DEPLOY_ARM
from agents.training.curve_settings import CurveSettings
from agents.training.hyperparams import DEFAULT_HYPERPARAMS as DEFAULT_HYPERPARAMS
from agents.training.hyperparams import ENV_ID as ENV_ID
from agents.training.hyperparams import lagrangian_settings as lagrangian_settings
from agents.training.hyperparams import packaged_entry as packaged_entry
from agents.training.hyperparams import read_block as _read_block
from agents.training.hyperparams import to_mapping as _mapping
from agents.training.ppo_kwargs import LinearSchedule as LinearSchedule
from agents.training.ppo_kwargs import parse_policy_kwargs as parse_policy_kwargs
from agents.training.ppo_kwargs import ppo_arguments as ppo_arguments

#: How training envs are batched: ``vector`` (the native vector env, shielded by
#: ``VectorBarrierShield``, through :class:`agents.SB3VecEnv`; the default) or ``dummy`` (SB3's
#: ``DummyVecEnv`` of single envs; kept for the training benchmark).
VEC_ENVS = ("vector", "dummy")
EVAL_SEED_BASE = 10_000
SCHEMA = "safe-exo/run/2"
#: The YAML entries of the multipliers, by arm (each arm's own; OmniSafe's names for the
#: cost-critic arms).
MULTIPLIER_ENTRIES = ("penalty_pid", "ppo_lag", "cppo_pid")
_NON_PPO_KEYS = (
    "n_envs",
    "n_timesteps",
    "policy",
    "env_kwargs",
    "shield_kwargs",
    *MULTIPLIER_ENTRIES,
)


def load_hyperparams(path: str | Path | None = None, env_id: str = ENV_ID) -> dict[str, Any]:
    """Read the rl-zoo style block of ``env_id`` from a YAML file.

    :param path: the YAML file (None: the packaged :data:`DEFAULT_HYPERPARAMS`).
    :param env_id: the block to read.
    :return: the block as given (``policy_kwargs`` still a string).
    :raises AgentInputError: if the file or block is missing, or a key is neither
        ``n_envs``/``n_timesteps``/``policy`` nor an argument of ``stable_baselines3.PPO``.
    """
    block = _read_block(path, env_id)
    from stable_baselines3 import PPO

    allowed = set(inspect.signature(PPO.__init__).parameters) - {"self", "env", "policy"}
    unknown = sorted(set(block) - allowed - set(_NON_PPO_KEYS))
    if unknown:
        raise AgentInputError(
            f"hyperparams {env_id!r} in {str(path or DEFAULT_HYPERPARAMS)!r}: unknown keys "
            f"{unknown}; expected {sorted(_NON_PPO_KEYS)} or stable_baselines3.PPO arguments"
        )
    return block


def shielded_arm_shield_kwargs() -> dict[str, Any]:
    """The shielded arm's ``BarrierShield`` keywords: the packaged YAML's ``shield_kwargs``, the
    one home of the tuned band rate and switch thresholds.

    :return: the keywords.
    :raises AgentInputError: if the entry is not a mapping.
    """
    return _mapping(_read_block(None, ENV_ID).get("shield_kwargs"), "shield_kwargs")


def multiplier_settings(arm: str, block: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The multiplier settings of an arm of :data:`~agents.training.arms.COST_LIMIT_ARMS`:
    the run's YAML entry of the arm over the packaged one's, validated.

    :param arm: ``penalty_pid``, ``ppo_lag`` or ``cppo_pid``.
    :param block: the run's YAML entry of that arm (None: the packaged one alone).
    :return: the settings as JSON data (:attr:`RunConfig.lagrangian`).
    :raises AgentInputError: for another arm, an unknown key or a value out of range.
    """
    if arm == "penalty_pid":
        return lagrangian_settings(block).to_dict()
    from agents.training.cost_multipliers import settings_class

    merged = {**packaged_entry(arm), **_mapping(block, arm)}
    return settings_class(arm).from_mapping(merged).to_dict()


def run_name(arm: str, seed: int) -> str:
    """``<arm>-seed<k>``: the stem of a run's files.

    :param arm: the arm.
    :param seed: the training seed.
    :return: the name.
    """
    return f"{arm}-seed{seed}"


@dataclass(frozen=True)
class RunConfig:
    """Everything that determines a run's figures (and nothing that does not, like paths).

    :param arm: one of :data:`ARMS`.
    :param seed: training seed; env ``i`` of the vector env is seeded ``seed + i``.
    :param timesteps: training env steps, summed over envs (rounded up to whole rollouts).
    :param n_envs: parallel training envs (a ``DummyVecEnv``).
    :param hyperparams: PPO keyword arguments (``policy`` included, ``policy_kwargs`` parsed).
    :param eval_episodes: evaluation episodes, on seeds ``eval_seed_base + i``.
    :param eval_seed_base: the seed of the first evaluation episode.
    :param penalty_lambda: λ of the penalty arm (None for the other arms).
    :param cost_limit: ``d`` of the arms of :data:`~agents.training.arms.COST_LIMIT_ARMS`, cost
        per episode (None for the others).
    :param lagrangian: the multiplier's settings (:func:`multiplier_settings`; empty
        for the other arms).
    :param vec_env: how training envs are batched, one of :data:`VEC_ENVS`.
    :param env_id: the Gymnasium id of the env.
    :param env_kwargs: keyword arguments of ``gymnasium.make``.
    :param shield_kwargs: keyword arguments of ``BarrierShield`` (shielded evaluation).
    :param max_episode_steps: override of the env's time limit (None: the env's own, 1000).
    :param curve: the held-out evaluation curve's settings (:mod:`agents.training.eval_curve`).
    """

    arm: str
    seed: int
    timesteps: int
    n_envs: int
    hyperparams: Mapping[str, Any]
    eval_episodes: int = 10
    eval_seed_base: int = EVAL_SEED_BASE
    penalty_lambda: float | None = None
    cost_limit: float | None = None
    lagrangian: Mapping[str, Any] = field(default_factory=dict)
    vec_env: str = "vector"
    env_id: str = ENV_ID
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    shield_kwargs: Mapping[str, Any] = field(default_factory=dict)
    max_episode_steps: int | None = None
    curve: CurveSettings = field(default_factory=CurveSettings)

    @property
    def name(self) -> str:
        """``<arm>-seed<k>``: the stem of the run's files."""
        return run_name(self.arm, self.seed)

    @property
    def eval_seeds(self) -> list[int]:
        """The env seeds of the evaluation episodes, one episode each."""
        return [self.eval_seed_base + i for i in range(self.eval_episodes)]

    def to_dict(self) -> dict[str, Any]:
        """The config as JSON data (an activation class becomes its dotted name)."""
        data = asdict(self)
        data["hyperparams"] = _describe(self.hyperparams)
        return data

    def config_hash(self) -> str:
        """Digest of :meth:`to_dict`, the results schema and
        :func:`~agents.identity.result_identity`.

        Equal hashes mean equal results, so a finished run is reused only while its options,
        the results version and the library versions are unchanged.

        :return: 16 hex digits.
        """
        payload = {"schema": SCHEMA, "identity": result_identity(), **self.to_dict()}
        text = json.dumps(payload, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _describe(value: Any) -> Any:
    """JSON-able view of hyperparams, keys sorted (an activation class becomes its dotted name)."""
    if isinstance(value, Mapping):
        return {str(k): _describe(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [_describe(v) for v in value]
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    return value


def _check_shield_kwargs(kwargs: Mapping[str, Any]) -> None:
    """Refuse a keyword ``BarrierShield`` does not take, before any training starts."""
    from shields import ShieldSettings

    allowed = {"certificate", "settings", *ShieldSettings.option_names()}
    unknown = sorted(set(kwargs) - allowed)
    if unknown:
        raise AgentInputError(
            f"shield_kwargs: unknown BarrierShield keywords {unknown}; expected some of "
            f"{sorted(allowed)}"
        )


def make_run_config(
    arm: str,
    seed: int,
    *,
    timesteps: int | None = None,
    n_envs: int | None = None,
    eval_episodes: int = 10,
    eval_seed_base: int = EVAL_SEED_BASE,
    penalty_lambda: float = DEFAULT_PENALTY_LAMBDA,
    cost_limit: float | None = None,
    hyperparams_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    max_episode_steps: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    shield_kwargs: Mapping[str, Any] | None = None,
    vec_env: str = "vector",
) -> RunConfig:
    """Build a validated :class:`RunConfig` from the YAML hyperparams plus explicit options.

    :param arm: one of :data:`ARMS`.
    :param seed: training seed, an int >= 0.
    :param timesteps: training env steps (None: the YAML's ``n_timesteps``).
    :param n_envs: parallel training envs (None: the YAML's ``n_envs``).
    :param eval_episodes: evaluation episodes, >= 1.
    :param eval_seed_base: the env seed of the first evaluation episode, >= 0 (the protocol's
        block of the run's seed: :meth:`agents.comparison.protocol.Protocol.eval_episodes_for`).
    :param penalty_lambda: λ >= 0 of the penalty arm (ignored by the other arms).
    :param cost_limit: ``d`` >= 0 of the arms of :data:`~agents.training.arms.COST_LIMIT_ARMS`
        (None: :data:`~agents.training.arms.DEFAULT_COST_LIMIT`, 0; ignored by the other arms).
    :param hyperparams_path: the YAML file (None: the packaged one).
    :param overrides: PPO keyword arguments replacing the file's (e.g. a tiny ``n_steps``).
    :param max_episode_steps: override of the env's time limit, >= 1 (None: the env's own).
    :param env_kwargs: keyword arguments of ``gymnasium.make``, over the YAML's ``env_kwargs``
        (every arm's).
    :param shield_kwargs: keyword arguments of ``BarrierShield`` (None: the YAML's
        ``shield_kwargs`` for the shielded arm and for the unshielded one's deployment under the
        shield, :data:`DEPLOY_ARM`; none for the others).
    :param vec_env: how training envs are batched, one of :data:`VEC_ENVS`.
    :return: the config.
    :raises AgentInputError: naming the option that is out of range.
    """
    check_arm(arm)
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise AgentInputError(f"seed must be an int >= 0, got {seed!r}")
    if vec_env not in VEC_ENVS:
        raise AgentInputError(f"vec_env must be one of {list(VEC_ENVS)}, got {vec_env!r}")
    block = load_hyperparams(hyperparams_path)
    block.update(overrides or {})
    entries = {name: block.pop(name, None) for name in MULTIPLIER_ENTRIES}
    env_kwargs = {**_mapping(block.pop("env_kwargs", None), "env_kwargs"), **(env_kwargs or {})}
    yaml_shield = _mapping(block.pop("shield_kwargs", None), "shield_kwargs")
    if shield_kwargs is None:  # the shielded arm's options, also for deploying the unshielded
        shield_kwargs = yaml_shield if arm in ("shielded", "unshielded") else {}
    _check_shield_kwargs(shield_kwargs)
    timesteps = int(timesteps if timesteps is not None else block.get("n_timesteps", 100_000))
    n_envs = int(n_envs if n_envs is not None else block.get("n_envs", 4))
    counts = {"timesteps": timesteps, "n_envs": n_envs, "eval_episodes": eval_episodes}
    for name, value in counts.items():
        if value < 1:
            raise AgentInputError(f"{name} must be >= 1, got {value!r}")
    if not isinstance(eval_seed_base, int | np.integer) or eval_seed_base < 0:
        raise AgentInputError(f"eval_seed_base must be an int >= 0, got {eval_seed_base!r}")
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
    limit, lag = None, {}
    if arm == "penalty_pid" and vec_env != "vector":
        raise AgentInputError(
            f"the penalty_pid arm trains on vec_env='vector' only, got {vec_env!r}"
        )
    if arm in COST_LIMIT_ARMS:
        limit = float(DEFAULT_COST_LIMIT if cost_limit is None else cost_limit)
        if not np.isfinite(limit) or limit < 0:
            raise AgentInputError(f"cost_limit must be a finite float >= 0, got {limit!r}")
        lag = multiplier_settings(arm, entries[arm])
    return RunConfig(
        arm=arm,
        seed=int(seed),
        timesteps=timesteps,
        n_envs=n_envs,
        hyperparams=ppo,
        eval_episodes=int(eval_episodes),
        eval_seed_base=int(eval_seed_base),
        penalty_lambda=lam,
        cost_limit=limit,
        lagrangian=lag,
        vec_env=vec_env,
        env_kwargs=dict(env_kwargs or {}),
        shield_kwargs=dict(shield_kwargs or {}),
        max_episode_steps=max_episode_steps,
    )
