"""Resumable training checkpoints: everything a run needs to go on as if never stopped.

A checkpoint (``<checkpoint_dir>/resume-<steps>.pkl``, written atomically; the previous one is
kept, older ones deleted) is taken at the start of a rollout, right after PPO's update, every
``checkpoint_freq`` env steps, at the same moment as the model archive ``model_<steps>_steps.zip``
(:class:`agents.training.callbacks.AtomicCheckpointCallback`), so every archive on disk has its
resume
state. A run resumes from the latest valid one (:func:`latest_checkpoint`: readable, of this
schema and config hash), and says so before it starts. It holds:

- the model archive (``model.save``: policy, **optimizer state**, ``num_timesteps``, the last
  observations and episode starts, SB3's episode buffer);
- the whole training env stack, pickled (the vector env's state and generators mid-episode,
  the shield's estimator, the cost penalty's λ, the episode totals, ``VecMonitor``'s);
- the Python, NumPy and torch generator states;
- the state of every stateful callback (safety counters and history, the ``penalty_pid``
  multiplier with its PID memory, the checkpoint schedule); the ``ppo_lag`` and ``cppo_pid``
  arms keep their cost critic, its optimizer, λ, its rule's state and the episode costs under
  way in the model archive itself;
- the run's config hash: a checkpoint of other settings or another identity (results
  version, library versions) is ignored.

Resuming loads all of it and calls ``learn(remaining, reset_num_timesteps=False)``, so the
learning-rate schedule, TensorBoard run folder and counters continue where they were.
"""

from __future__ import annotations

import io
import pickle
import random
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.io import model_bytes
from shields.fileio import atomic_write_bytes

SCHEMA = "safe-exo/resume/1"
#: Resume checkpoints kept in a run's folder: the newest, and one to fall back on.
KEEP = 2


def checkpoint_path(checkpoint_dir: str | Path, steps: int) -> Path:
    """The resume checkpoint of ``checkpoint_dir`` taken at ``steps`` env steps.

    :param checkpoint_dir: the run's checkpoint folder.
    :param steps: the env steps of the checkpoint.
    """
    return Path(checkpoint_dir) / f"resume-{int(steps)}.pkl"


def _by_steps(checkpoint_dir: str | Path) -> list[tuple[int, Path]]:
    """The resume files of the folder, newest first."""
    found = []
    for path in Path(checkpoint_dir).glob("resume-*.pkl"):
        steps = path.stem.removeprefix("resume-")
        if steps.isdigit():
            found.append((int(steps), path))
    return sorted(found, reverse=True)


def latest_checkpoint(
    checkpoint_dir: str | Path, config_hash: str
) -> tuple[Path, dict[str, Any]] | None:
    """The newest checkpoint of this run that loads: a truncated or foreign file is passed
    over for the one before it.

    :param checkpoint_dir: the run's checkpoint folder.
    :param config_hash: the run's config hash.
    :return: ``(path, state)`` (see :func:`load_checkpoint`), or None if none is valid.
    """
    for _, path in _by_steps(checkpoint_dir):
        state = load_checkpoint(path, config_hash)
        if state is not None:
            return path, state
    return None


def _rng_state() -> dict[str, Any]:
    import torch

    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002  (SB3 seeds the legacy global)
        "torch": torch.get_rng_state(),
    }


def _set_rng_state(state: Mapping[str, Any]) -> None:
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


def save_checkpoint(
    path: str | Path, model: Any, callbacks: Mapping[str, Any], config_hash: str
) -> Path:
    """Write a resumable checkpoint of ``model`` (see the module docstring).

    :param path: the checkpoint file (:func:`checkpoint_path`).
    :param model: the PPO model (its env is the training env stack).
    :param callbacks: the stateful callbacks by name (each with ``state_dict()``).
    :param config_hash: the run's :meth:`~agents.training.config.RunConfig.config_hash`.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    state = {
        "schema": SCHEMA,
        "config_hash": config_hash,
        "num_timesteps": int(model.num_timesteps),
        "model_zip": model_bytes(model),
        "venv": pickle.dumps(model.get_env()),
        "rng": _rng_state(),
        "callbacks": {name: cb.state_dict() for name, cb in callbacks.items()},
    }
    return atomic_write_bytes(path, pickle.dumps(state))


def load_checkpoint(path: str | Path, config_hash: str) -> dict[str, Any] | None:
    """Read a checkpoint of this run; None if there is none, it is unreadable or of other
    settings.

    :param path: the checkpoint file.
    :param config_hash: the run's config hash.
    :return: the checkpoint's contents, or None.
    """
    try:
        state = pickle.loads(Path(path).read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
        return None
    ok = isinstance(state, dict) and state.get("schema") == SCHEMA
    return state if ok and state.get("config_hash") == config_hash else None


def restore(
    state: Mapping[str, Any],
    callbacks: Mapping[str, Any],
    algorithm: Any = None,
    **load_kwargs: Any,
) -> Any:
    """Rebuild the model and env stack of a checkpoint and restore generators and callbacks.

    :param state: from :func:`load_checkpoint`.
    :param callbacks: the run's stateful callbacks by name (each with ``load_state_dict()``).
    :param algorithm: the model's class (None: ``stable_baselines3.PPO``; a
        :class:`~agents.training.ppo_lagrangian.PPOLagrangian` archive keeps its cost critic,
        λ and its rule's state).
    :param load_kwargs: passed to ``load`` (e.g. ``tensorboard_log``).
    :return: the model, its env set, ready for ``learn(..., reset_num_timesteps=False)``.
    """
    from stable_baselines3 import PPO

    venv = pickle.loads(state["venv"])
    model = (algorithm or PPO).load(
        io.BytesIO(state["model_zip"]), env=venv, device="cpu", force_reset=False, **load_kwargs
    )
    for name, cb in callbacks.items():
        cb.load_state_dict(state["callbacks"][name])
    _set_rng_state(state["rng"])  # PPO.load re-seeded the generators: undo that
    return model


class ResumeCheckpointCallback(BaseCallback):
    """Write :func:`save_checkpoint` at the start of the first rollout after every
    ``save_freq`` env steps, keeping the newest :data:`KEEP` of them.

    :param save_freq: env steps between checkpoints, > 0.
    :param path: the checkpoint folder.
    :param config_hash: the run's config hash.
    :param stateful: the callbacks whose state goes into the checkpoint, by name.
    """

    STATE_KEYS = ("_saved",)

    def __init__(
        self, save_freq: int, path: str | Path, config_hash: str, stateful: Mapping[str, Any]
    ) -> None:
        super().__init__(0)
        self.save_freq = int(save_freq)
        self.dir = Path(path)
        self.config_hash = config_hash
        self.stateful = dict(stateful)
        self._saved = 0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        due = int(self.model.num_timesteps) // self.save_freq
        if due > self._saved:
            self._saved = due
            path = checkpoint_path(self.dir, int(self.model.num_timesteps))
            save_checkpoint(path, self.model, {**self.stateful, "resume": self}, self.config_hash)
            for _, old in _by_steps(self.dir)[KEEP:]:
                old.unlink(missing_ok=True)

    def state_dict(self) -> dict[str, Any]:
        """The checkpoint schedule."""
        return {k: getattr(self, k) for k in self.STATE_KEYS}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        :param state: a state from :meth:`state_dict`.
        """
        for key in self.STATE_KEYS:
            setattr(self, key, state[key])
