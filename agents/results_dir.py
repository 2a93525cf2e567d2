"""A comparison's results folder never loses results: it records the settings that made it.

``DIR/settings.json`` holds every option that changes a run's figures (timesteps, envs,
evaluation episodes, PPO and Lagrangian hyperparameters, penalty λ, cost limit, env and shield
arguments, the training path) and their identity (:func:`agents.training.config.result_identity`:
the
results version and the library versions). Before any work starts, :func:`prepare` checks
``--out``:

- it must be a folder we can write (or creatable); otherwise one clear
  :class:`~agents.errors.AgentInputError`;
- if it holds results made with other settings or another identity, the run is refused,
  naming what differs (e.g. ``identity.results_version: 1 -> 2``), and nothing in the folder
  changes, unless ``force`` is given: then the old folder is kept under a new name
  (``DIR.old-<UTC time>``) and a new one is started;
- with the same settings, more arms or seeds add to the folder (its summary covers every
  finished run), and finished runs are reused.
"""

from __future__ import annotations

import datetime as dt
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agents.errors import AgentInputError
from shields.fileio import dumps_json, read_json, write_json

SETTINGS_FILE = "settings.json"
SCHEMA = "safe-exo/compare-settings/2"


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, Mapping) and data:
        out: dict[str, Any] = {}
        for key, value in data.items():
            out.update(_flat(value, f"{prefix}{key}."))
        return out
    return {prefix.rstrip("."): data}


def differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """The settings that differ, as ``"name: old -> new"`` (nested names dotted).

    :param old: the recorded settings.
    :param new: the settings of this run.
    :return: one line per differing setting, sorted by name.
    """
    a = _flat(dict(old))
    b = _flat(dict(new))
    missing = object()
    return [
        f"{k}: {a.get(k, '(unset)')!r} -> {b.get(k, '(unset)')!r}"
        for k in sorted(set(a) | set(b))
        if a.get(k, missing) != b.get(k, missing)
    ]


def _check_writable(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise AgentInputError(f"--out {str(out)!r} exists and is a file; expected a folder")
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise AgentInputError(f"--out {str(out)!r}: {str(probe)!r} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise AgentInputError(f"--out {str(out)!r}: folder {str(probe)!r} is not writable")


def _has_results(out: Path) -> bool:
    return out.is_dir() and any(out.iterdir())


def _set_aside(out: Path) -> Path:
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    target = out.with_name(f"{out.name}.old-{stamp}")
    k = 1
    while target.exists():
        target = out.with_name(f"{out.name}.old-{stamp}-{k}")
        k += 1
    out.rename(target)
    return target


def prepare(out: str | Path, settings: Mapping[str, Any], *, force: bool = False) -> Path | None:
    """Check ``out`` and record ``settings`` in it (see the module docstring).

    :param out: the results folder.
    :param settings: this run's settings (JSON data).
    :param force: keep results of other settings under a new name and start afresh.
    :return: where old results were moved (None if nothing was moved).
    :raises AgentInputError: ``out`` is a file or not writable, or holds results of other
        settings (without ``force``); nothing in ``out`` was changed.
    """
    out = Path(out)
    _check_writable(out)
    record = {"schema": SCHEMA, **settings}
    moved = None
    if _has_results(out):
        path = out / SETTINGS_FILE
        try:
            old = read_json(path)
        except FileNotFoundError:
            old = None
        except ValueError as exc:
            raise AgentInputError(
                f"--out {str(out)!r}: {SETTINGS_FILE} is unreadable: {exc}"
            ) from exc
        diff = differences(old, record) if isinstance(old, dict) else None
        if diff:
            if not force:
                raise AgentInputError(
                    f"--out {str(out)!r} holds results made with other settings: "
                    + "; ".join(diff)
                    + ". Use another --out, or --force to keep the old folder under a new "
                    "name and start afresh"
                )
            moved = _set_aside(out)
        elif diff is None:
            if not force:
                raise AgentInputError(
                    f"--out {str(out)!r} is not empty and records no settings "
                    f"({SETTINGS_FILE} missing); use another --out, or --force to keep it "
                    "under a new name"
                )
            moved = _set_aside(out)
    path = out / SETTINGS_FILE
    if not path.exists() or moved is not None:
        write_json(path, record)
    return moved


def settings_text(settings: Mapping[str, Any]) -> str:
    """The settings as indented JSON (for messages and logs).

    :param settings: the settings.
    :return: the text.
    """
    return dumps_json(dict(settings))
