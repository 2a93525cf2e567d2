"""Atomic writes: an interrupted write leaves the old file intact and no temporary file."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import pytest
from matplotlib.figure import Figure

from agents import io as aio


def _listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_write_json_round_trip_and_strict_json(tmp_path: Path) -> None:
    import numpy as np

    path = tmp_path / "sub" / "r.json"
    aio.write_json(path, {"a": np.float64(1.5), "b": [np.int64(2)], "nan": float("nan")})
    text = path.read_text()
    assert "NaN" not in text  # strict JSON: a non-finite float is written as null
    assert json.loads(text) == {"a": 1.5, "b": [2], "nan": None}
    assert _listing(path.parent) == ["r.json"]


class _Boom(RuntimeError):
    pass


def test_interrupted_write_keeps_old_file_and_leaves_no_temp(tmp_path, monkeypatch) -> None:
    path = tmp_path / "summary.json"
    aio.write_json(path, {"version": 1})
    original = path.read_bytes()
    real_fdopen = os.fdopen

    class HalfWriter(io.RawIOBase):
        """Writes the first half of what it is given, then fails like a full disk."""

        def __init__(self, handle) -> None:
            self.handle = handle

        def write(self, data) -> int:
            self.handle.write(bytes(data)[: len(data) // 2])
            self.handle.flush()
            raise _Boom("disk full")

        def __enter__(self):
            return self

        def __exit__(self, *exc) -> None:
            self.handle.close()

    monkeypatch.setattr(aio.os, "fdopen", lambda fd, mode: HalfWriter(real_fdopen(fd, mode)))
    with pytest.raises(_Boom):
        aio.write_json(path, {"version": 2, "padding": "x" * 1000})
    assert path.read_bytes() == original
    assert _listing(tmp_path) == ["summary.json"]


def test_interrupt_before_replace_keeps_old_file(tmp_path, monkeypatch) -> None:
    path = tmp_path / "runs.csv"
    aio.write_csv(path, [{"a": 1}], ["a"])
    before = path.read_text()

    def fail_replace(src, dst):
        raise KeyboardInterrupt  # Ctrl-C at the worst moment: after the data, before the rename

    monkeypatch.setattr(aio.os, "replace", fail_replace)
    with pytest.raises(KeyboardInterrupt):
        aio.write_csv(path, [{"a": 2}], ["a"])
    assert path.read_text() == before
    assert _listing(tmp_path) == ["runs.csv"]


def test_interrupted_figure_save_keeps_old_png(tmp_path, monkeypatch) -> None:
    path = tmp_path / "plot.png"
    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    aio.save_figure(fig, path)
    old = path.read_bytes()
    assert old.startswith(b"\x89PNG")
    monkeypatch.setattr(aio.os, "fsync", lambda fd: (_ for _ in ()).throw(_Boom("io")))
    fig.add_subplot().plot([0, 1], [1, 0])
    with pytest.raises(_Boom):
        aio.save_figure(fig, path)
    assert path.read_bytes() == old
    assert _listing(tmp_path) == ["plot.png"]


def test_csv_and_markdown(tmp_path: Path) -> None:
    path = aio.write_csv(tmp_path / "t.csv", [{"a": 1, "b": None}, {"a": 2}], ["a", "b"])
    with open(path, newline="") as handle:
        assert list(csv.DictReader(handle)) == [{"a": "1", "b": ""}, {"a": "2", "b": ""}]
    md = aio.markdown_table(["x", "y"], [["1", "a|b"]])
    assert md.splitlines() == ["| x | y |", "| --- | --- |", "| 1 | a\\|b |"]
    with pytest.raises(ValueError, match="has 1 cells, expected 2"):
        aio.markdown_table(["x", "y"], [["1"]])
