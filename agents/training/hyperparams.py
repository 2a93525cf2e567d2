"""The packaged hyperparameter YAML (``agents/hyperparams/ppo.yml``, the one home of every
tuned number) and its entries as written; re-exported by :mod:`agents.training.config`. A module
of its own so that the multipliers (:mod:`agents.training.cost_multipliers`) read their defaults
without importing the run configuration."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from agents.errors import AgentInputError

if TYPE_CHECKING:
    from agents.training.lagrangian import LagrangianSettings

ENV_ID = "SafeExo-v0"
DEFAULT_HYPERPARAMS = Path(__file__).resolve().parents[1] / "hyperparams" / "ppo.yml"


def read_block(path: str | Path | None, env_id: str) -> dict[str, Any]:
    """The YAML block of ``env_id`` as written.

    :param path: the YAML file (None: :data:`DEFAULT_HYPERPARAMS`).
    :param env_id: the block.
    :return: the block.
    :raises AgentInputError: if the file or the block is missing.
    """
    path = Path(path) if path is not None else DEFAULT_HYPERPARAMS
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise AgentInputError(f"hyperparams file {str(path)!r} does not exist") from exc
    if not isinstance(data, dict) or env_id not in data:
        keys = sorted(data) if isinstance(data, dict) else []
        raise AgentInputError(f"hyperparams file {str(path)!r} has no block {env_id!r}: {keys}")
    return dict(data[env_id])


def to_mapping(value: Any, name: str) -> dict[str, Any]:
    """A YAML entry as a dict (None: empty).

    :param value: the entry.
    :param name: its name, for the error.
    :return: the dict.
    :raises AgentInputError: if it is not a mapping.
    """
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise AgentInputError(f"hyperparams {name} must be a mapping of keywords, got {value!r}")
    return dict(value)


def packaged_entry(name: str) -> dict[str, Any]:
    """An entry of the packaged YAML's block, as written.

    :param name: the entry (e.g. ``"ppo_lag"``).
    :return: its mapping (empty if absent).
    :raises AgentInputError: if the entry is not a mapping.
    """
    return to_mapping(read_block(None, ENV_ID).get(name), name)


def lagrangian_settings(block: Mapping[str, Any] | None = None) -> LagrangianSettings:
    """The ``penalty_pid`` arm's multiplier settings: ``block`` (a YAML's ``penalty_pid`` entry)
    over the packaged YAML's, the one home of their defaults.

    :param block: the entry of the run's YAML (None: the packaged YAML's alone).
    :return: the validated settings.
    :raises AgentInputError: for an unknown key or a value out of range.
    """
    from agents.training.lagrangian import LagrangianSettings  # SB3 is imported on first use only

    return LagrangianSettings.from_mapping(
        {**packaged_entry("penalty_pid"), **to_mapping(block, "penalty_pid")}
    )
