"""Result files: CSV and Markdown tables, figures (the atomic write itself is tested in
``tests/shields/test_fileio.py``)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from matplotlib.figure import Figure

from agents import io as aio
from shields import fileio


class _Boom(RuntimeError):
    pass


def test_csv_and_markdown(tmp_path: Path) -> None:
    path = aio.write_csv(tmp_path / "t.csv", [{"a": 1, "b": None}, {"a": 2, "c": 3}], ["a", "b"])
    with open(path, newline="") as handle:
        assert list(csv.DictReader(handle)) == [{"a": "1", "b": ""}, {"a": "2", "b": ""}]
    md = aio.markdown_table(["x", "y"], [["1", "a|b"]])
    assert md.splitlines() == ["| x | y |", "| --- | --- |", "| 1 | a\\|b |"]
    with pytest.raises(ValueError, match="has 1 cells, expected 2"):
        aio.markdown_table(["x", "y"], [["1"]])


def test_interrupted_figure_save_keeps_old_png(tmp_path, monkeypatch) -> None:
    path = tmp_path / "plot.png"
    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    aio.save_figure(fig, path)
    old = path.read_bytes()
    assert old.startswith(b"\x89PNG")
    aio.save_figure(fig, tmp_path / "plot.pdf")  # the format follows the suffix
    assert (tmp_path / "plot.pdf").read_bytes().startswith(b"%PDF")
    monkeypatch.setattr(fileio.os, "fsync", lambda fd: (_ for _ in ()).throw(_Boom("io")))
    fig.add_subplot().plot([0, 1], [1, 0])
    with pytest.raises(_Boom):
        aio.save_figure(fig, path)
    assert path.read_bytes() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plot.pdf", "plot.png"]
