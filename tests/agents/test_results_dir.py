"""The results folder's settings record: differences are named, nothing changes on refusal."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.errors import AgentInputError
from agents.results_dir import SETTINGS_FILE, differences, prepare


def test_differences_name_nested_settings() -> None:
    old = {"timesteps": 100, "hyperparams": {"n_steps": 64, "lr": 1e-3}, "env_kwargs": {}}
    new = {"timesteps": 200, "hyperparams": {"n_steps": 64, "lr": 3e-4}, "env_kwargs": {"kh": 8}}
    assert differences(old, new) == [
        "env_kwargs: {} -> '(unset)'",
        "env_kwargs.kh: '(unset)' -> 8",
        "hyperparams.lr: 0.001 -> 0.0003",
        "timesteps: 100 -> 200",
    ]
    assert differences(new, new) == []


def test_prepare_records_then_refuses_other_settings(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert prepare(out, {"timesteps": 1}) is None
    assert (out / SETTINGS_FILE).exists()
    (out / "runs").mkdir()
    (out / "runs" / "a.json").write_text("{}")
    assert prepare(out, {"timesteps": 1}) is None  # same settings: fine
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(AgentInputError, match="timesteps: 1 -> 2"):
        prepare(out, {"timesteps": 2})
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == snapshot
    moved = prepare(out, {"timesteps": 2}, force=True)
    assert moved is not None and moved.name.startswith("out.old-")
    assert {moved / p.relative_to(out) for p in snapshot} == {
        p for p in moved.rglob("*") if p.is_file()
    }
    assert [p.name for p in out.iterdir()] == [SETTINGS_FILE]


def test_a_non_empty_folder_without_settings_is_not_taken_over(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(AgentInputError, match="records no settings"):
        prepare(tmp_path, {"timesteps": 1})
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]
