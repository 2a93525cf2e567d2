"""Atomic writes and the JSON encoder: an interrupted write leaves the old file intact and no
temporary file; new files get ``open()``'s mode, existing files keep theirs."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import stat
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shields import fileio


def _listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


class _Boom(RuntimeError):
    pass


@dataclasses.dataclass(frozen=True)
class _Point:
    x: float
    tags: tuple[str, ...]


def test_write_json_round_trip_and_strict_json(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "deeper" / "r.json"  # missing parents are created
    obj = {
        "a": np.float64(1.5),
        "b": [np.int64(2), np.bool_(True)],
        "nan": float("nan"),
        "inf": np.float32("inf"),
        "arr": np.array([[1.0, np.nan], [3.0, 4.0]]),
        "path": Path("runs") / "x.json",
        "point": _Point(0.25, ("a", "b")),
        7: "int key",
    }
    assert fileio.write_json(path, obj) == path
    text = path.read_text(encoding="utf-8")
    assert "NaN" not in text and "Infinity" not in text  # strict JSON: non-finite -> null
    assert json.loads(text) == {
        "a": 1.5,
        "b": [2, True],
        "nan": None,
        "inf": None,
        "arr": [[1.0, None], [3.0, 4.0]],
        "path": "runs/x.json",
        "point": {"x": 0.25, "tags": ["a", "b"]},
        "7": "int key",
    }
    assert text == fileio.dumps_json(obj) and text.endswith("}\n")
    assert _listing(path.parent) == ["r.json"]


def test_jsonable_gives_python_types_not_numpy_subclasses() -> None:
    out = fileio.jsonable({"f": np.float64(2.0), "i": np.int32(3), "l": np.arange(2)})
    assert type(out["f"]) is float and type(out["i"]) is int
    assert [type(v) for v in out["l"]] == [int, int]


def test_jsonable_rejects_unknown_types_by_name() -> None:
    class Opaque:
        pass

    with pytest.raises(TypeError, match=r"type .*Opaque"):
        fileio.jsonable({"ok": 1, "bad": [Opaque()]})


json_values = st.recursive(
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(),
        st.booleans(),
        st.none(),
        st.text(max_size=5),
        st.floats(allow_nan=True).map(np.float64),
        st.integers(-5, 5).map(np.int64),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.tuples(inner, inner),
        st.dictionaries(st.text(max_size=3), inner, max_size=3),
        st.lists(st.floats(allow_nan=True), max_size=3).map(np.array),
    ),
    max_leaves=12,
)


@given(json_values)
def test_jsonable_always_gives_strict_json_and_is_idempotent(obj: Any) -> None:
    plain = fileio.jsonable(obj)
    text = json.dumps(plain, allow_nan=False)  # raises on NaN or on a non-JSON type
    assert json.loads(text) == plain
    assert fileio.jsonable(plain) == plain
    assert json.loads(fileio.dumps_json(obj)) == plain


class _ExplodingMapping(Mapping[str, Any]):
    """A mapping that fails after yielding some items: an error mid-serialisation."""

    def __getitem__(self, key: str) -> Any:
        return 1.0

    def __len__(self) -> int:
        return 3

    def __iter__(self) -> Iterator[str]:
        yield "first"
        yield "second"
        raise _Boom("mid-serialisation")


def test_error_mid_serialisation_keeps_old_file_and_creates_no_temp(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    fileio.write_json(path, {"version": 1})
    original = path.read_bytes()
    with pytest.raises(_Boom, match="mid-serialisation"):
        fileio.write_json(path, {"version": 2, "data": [1, 2, _ExplodingMapping()]})
    with pytest.raises(TypeError, match="object"):
        fileio.write_json(path, {"version": 3, "bad": object()})
    assert path.read_bytes() == original
    assert _listing(tmp_path) == ["summary.json"]


def test_half_written_data_never_reaches_the_destination(tmp_path, monkeypatch) -> None:
    path = tmp_path / "summary.json"
    fileio.write_json(path, {"version": 1})
    original = path.read_bytes()
    real_fdopen = os.fdopen

    class HalfWriter(io.RawIOBase):
        """Writes the first half of what it is given, then fails like a full disk."""

        def __init__(self, handle: Any) -> None:
            self.handle = handle

        def fileno(self) -> int:
            return self.handle.fileno()

        def write(self, data: Any) -> int:
            self.handle.write(bytes(data)[: len(data) // 2])
            self.handle.flush()
            raise _Boom("disk full")

        def __enter__(self) -> HalfWriter:
            return self

        def __exit__(self, *exc: Any) -> None:
            self.handle.close()

    monkeypatch.setattr(fileio.os, "fdopen", lambda fd, mode: HalfWriter(real_fdopen(fd, mode)))
    with pytest.raises(_Boom):
        fileio.write_json(path, {"version": 2, "padding": "x" * 1000})
    assert path.read_bytes() == original
    assert _listing(tmp_path) == ["summary.json"]


@pytest.mark.parametrize("failing", ["fsync", "replace"])
def test_failure_before_the_rename_keeps_old_file(tmp_path, monkeypatch, failing: str) -> None:
    path = tmp_path / "table.csv"
    fileio.atomic_write_text(path, "a\n1\n")

    def fail(*args: Any) -> None:
        raise KeyboardInterrupt  # Ctrl-C at the worst moment: after the data, before the rename

    monkeypatch.setattr(fileio.os, failing, fail)
    with pytest.raises(KeyboardInterrupt):
        fileio.atomic_write_text(path, "a\n2\n")
    assert path.read_text() == "a\n1\n"
    assert _listing(tmp_path) == ["table.csv"]


def test_temp_file_is_in_the_destination_directory(tmp_path, monkeypatch) -> None:
    sources: list[Path] = []
    real_replace = os.replace

    def spy(src: Any, dst: Any) -> None:
        sources.append(Path(src))
        real_replace(src, dst)

    monkeypatch.setattr(fileio.os, "replace", spy)
    dest = tmp_path / "out" / "model.zip"
    fileio.atomic_write_bytes(dest, b"\x00\x01zip")
    assert dest.read_bytes() == b"\x00\x01zip"
    (src,) = sources
    assert src.parent == dest.parent and src.name.startswith(fileio.TEMP_PREFIX)


def test_text_is_utf8_and_newlines_are_kept(tmp_path: Path) -> None:
    text = "α = 0.68 ± 0.01\r\nB̂ ≤ 0\n"
    path = fileio.atomic_write_text(tmp_path / "t.md", text)
    assert path.read_bytes() == text.encode("utf-8")


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002, 0o000])
def test_new_file_gets_the_mode_open_would_give(tmp_path: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        oracle = tmp_path / "plain.txt"
        with open(oracle, "w") as handle:  # the reference: what a plain open() creates
            handle.write("x")
        fileio.atomic_write_text(tmp_path / "atomic.txt", "x")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "atomic.txt") == _mode(oracle) == 0o666 & ~umask


@pytest.mark.parametrize("mode", [0o600, 0o640, 0o664, 0o444])
def test_existing_file_keeps_its_mode(tmp_path: Path, mode: int) -> None:
    path = tmp_path / "cert.json"
    fileio.write_json(path, {"v": 1})
    path.chmod(mode)
    fileio.write_json(path, {"v": 2})
    assert _mode(path) == mode
    assert json.loads(path.read_text()) == {"v": 2}


def test_read_json_reads_what_write_json_wrote_and_refuses_nan(tmp_path: Path) -> None:
    path = fileio.write_json(tmp_path / "r.json", {"a": [1, 2.5, None]})
    assert fileio.read_json(path) == {"a": [1, 2.5, None]}
    (tmp_path / "nan.json").write_text('{"a": NaN}')
    with pytest.raises(ValueError, match="non-finite number NaN"):
        fileio.read_json(tmp_path / "nan.json")
