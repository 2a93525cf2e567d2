"""A compare folder's finished runs: the ones its settings would make as they are (same
config hash), found in it, or copied in from another folder (``safe-exo compare --reuse-from``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.errors import AgentInputError

if TYPE_CHECKING:
    from agents.training.config import RunConfig


def finished_runs(out: Path, make: Callable[[str, int], RunConfig]) -> dict[str, dict[str, Any]]:
    """Every run JSON in ``out/runs`` that matches its config under these settings.

    :param out: the compare folder.
    :param make: the comparison's run config of an arm and a seed.
    :return: the runs by name.
    """
    from shields.fileio import read_json

    found: dict[str, dict[str, Any]] = {}
    for path in sorted((out / "runs").glob("*.json")):
        try:
            result = read_json(path)
            config = make(result["arm"], int(result["seed"]))
        except (ValueError, KeyError, TypeError, AgentInputError):
            continue
        if result.get("config_hash") == config.config_hash():
            found[config.name] = result
    return found


def reuse_runs(
    src: Path, out: Path, make: Callable[[str, int], RunConfig], wanted: set[str]
) -> list[str]:
    """Copy into ``out`` the finished runs of another compare folder that this comparison
    would make as they are (same config hash: same settings, results version and library
    versions), with their models, and the per-episode caches of the optima and the PI anchor
    (each checks its own key when read). Nothing in ``out`` is replaced.

    :param src: the folder to copy from.
    :param out: the compare folder.
    :param make: the comparison's run config of an arm and a seed.
    :param wanted: the names of the runs this comparison makes.
    :return: the names of the runs copied.
    :raises AgentInputError: when ``src`` is not a compare folder.
    """
    from shields.fileio import atomic_write_bytes, read_json, write_json

    if not (src / "runs").is_dir():
        raise AgentInputError(f"--reuse-from {src}: not a compare folder (it has no runs/)")
    copied = []
    for name, result in sorted(finished_runs(src, make).items()):
        model = src / "models" / f"{name}.zip"
        if name not in wanted or (out / "runs" / f"{name}.json").exists() or not model.is_file():
            continue
        atomic_write_bytes(out / "models" / f"{name}.zip", model.read_bytes())
        write_json(out / "runs" / f"{name}.json", result)  # after its model: never one alone
        copied.append(name)
    for cache in ("oracles.json", "anchors.json"):
        if (src / cache).is_file() and not (out / cache).exists():
            write_json(out / cache, read_json(src / cache))
    return copied
