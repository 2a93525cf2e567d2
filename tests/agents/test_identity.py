"""A result's identity (agents/identity.py): its settings, the results version and the library
versions, and not the bytes of the sources."""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import agents.identity
from agents.errors import AgentInputError
from agents.identity import RESULTS_VERSION, result_identity
from agents.training.config import make_run_config

ROOT = Path(__file__).resolve().parents[2]


def test_a_results_identity_is_the_results_version_and_the_library_versions() -> None:
    import cvxpy
    import numpy
    import scipy
    import stable_baselines3
    import torch

    identity = result_identity()
    assert identity["results_version"] == RESULTS_VERSION
    modules = {
        "numpy": numpy,
        "scipy": scipy,
        "cvxpy": cvxpy,
        "gymnasium": gym,
        "torch": torch,
        "stable-baselines3": stable_baselines3,
    }
    assert {name: identity["versions"][name] for name in modules} == {
        name: module.__version__ for name, module in modules.items()
    }
    assert identity["versions"]["safe-exo"] == importlib.metadata.version("safe-exo")


def test_another_results_version_or_library_version_is_another_hash(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    config = make_run_config("shielded", 0)
    before = config.config_hash()
    monkeypatch.setattr(agents.identity, "RESULTS_VERSION", RESULTS_VERSION + 1)
    assert config.config_hash() != before
    monkeypatch.undo()
    assert config.config_hash() == before
    real = importlib.metadata.version
    monkeypatch.setattr(
        importlib.metadata, "version", lambda name: "0.0" if name == "torch" else real(name)
    )
    assert config.config_hash() != before


def test_a_distribution_that_is_not_installed_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(agents.identity, "IDENTITY_DISTRIBUTIONS", ("numpy", "no-such-dist"))
    with pytest.raises(AgentInputError, match="'no-such-dist' is not installed"):
        result_identity()


def test_an_edit_to_the_sources_that_changes_no_figure_keeps_the_hash(tmp_path: Path) -> None:
    """The hash is not a digest of source bytes: the packages copied with a comment added to
    every module give the same hash (read in a fresh interpreter that imports the copy)."""
    for package in ("shields", "safe_exo_env", "agents"):
        shutil.copytree(
            ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    for module in tmp_path.rglob("*.py"):
        module.write_text(module.read_text(encoding="utf-8") + "# an edit\n", encoding="utf-8")
    code = (
        "import shields; from agents.training.config import make_run_config; "
        "print(shields.__file__); print(make_run_config('shielded', 0).config_hash())"
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    where, digest = out.stdout.split()
    assert Path(where).is_relative_to(tmp_path)
    assert digest == make_run_config("shielded", 0).config_hash()
