"""``--env MODULE:CLASS`` finds a module in the current folder, as ``python -m`` does."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from agents.errors import AgentInputError
from agents.verification.user import _env_class

MODULE = """
import gymnasium as gym


class HereEnv(gym.Env):
    pass
"""


def test_a_module_in_the_working_directory_is_found_and_the_path_restored(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "here_env_mod.py").write_text(MODULE)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delitem(sys.modules, "here_env_mod", raising=False)
    path_before = list(sys.path)
    cls = _env_class("here_env_mod:HereEnv")
    assert (
        cls.__name__ == "HereEnv" and Path(sys.modules[cls.__module__].__file__).parent == tmp_path
    )
    assert sys.path == path_before
    monkeypatch.delitem(sys.modules, "here_env_mod")


def test_a_missing_module_says_where_it_was_looked_for(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(AgentInputError, match=f"current folder {tmp_path}"):
        _env_class("no_such_env_mod:Env")
