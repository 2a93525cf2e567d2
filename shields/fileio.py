"""Atomic file writes and the project's one JSON encoder.

Every file the project writes (certificates, run results, tables, figures, models, benchmark
reports) goes through :func:`atomic_write_bytes`. The data is written to a temporary file in the
destination's own directory (so the final rename never crosses a file system), flushed and
fsynced, then moved over the destination with :func:`os.replace`. A reader therefore sees the
old file or the complete new one, never a truncated mix; a write interrupted by an exception or
Ctrl-C removes its temporary file and leaves the old file as it was.

Permissions follow one policy: a new file gets the mode a plain ``open(path, "w")`` would give
it (``0o666`` less the process umask, applied by the kernel when the temporary file is
created); a file that already exists keeps its mode.

:func:`jsonable` is the one conversion to plain JSON data (numpy scalars and arrays, paths,
dataclasses, tuples; non-finite floats become ``null`` because strict JSON has no NaN).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import secrets
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

#: Prefix of the temporary files (hidden, and easy to spot if a process is killed mid-write).
TEMP_PREFIX = ".tmp-"
#: Indentation of every JSON file the project writes.
JSON_INDENT = 2

PathLike = str | os.PathLike[str]


def jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON data (dicts, lists, str, int, float, bool, None).

    Mappings become dicts with ``str`` keys; lists, tuples and sets become lists; numpy
    arrays and scalars become Python numbers (through ``tolist``); paths become strings;
    dataclass instances become dicts of their fields; non-finite floats become ``None``.

    :param obj: the value to convert.
    :return: the converted value (a new object; ``obj`` is not modified).
    :raises TypeError: for a value of any other type, naming that type.
    """
    if obj is None or isinstance(obj, str | bool | int):
        return obj
    if isinstance(obj, float):  # np.float64 included: it subclasses float
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, set | frozenset):
        return [jsonable(v) for v in sorted(obj, key=repr)]
    if isinstance(obj, np.ndarray | np.generic):
        return jsonable(obj.tolist())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    raise TypeError(
        f"jsonable: cannot convert a value of type {type(obj).__qualname__} ({obj!r:.80}) to "
        "JSON; expected a mapping, sequence, number, string, None, numpy value, path or "
        "dataclass"
    )


def dumps_json(obj: Any) -> str:
    """Strict JSON text of ``obj`` (see :func:`jsonable`): insertion order, indent 2, a final
    newline.

    :param obj: the value to serialise.
    :return: the JSON text.
    """
    return json.dumps(jsonable(obj), indent=JSON_INDENT, allow_nan=False) + "\n"


def _open_temp(dest: Path) -> tuple[int, Path]:
    """Create a new temporary file beside ``dest``; return its descriptor and path.

    ``os.open`` with mode ``0o666`` lets the kernel apply the umask, exactly as ``open()``
    does, without reading the umask (which can only be done by changing it, a race with other
    threads).
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    while True:
        tmp = dest.with_name(f"{TEMP_PREFIX}{dest.name}.{secrets.token_hex(6)}")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:  # a name clash with another writer: draw a new name
            continue


def _fsync_directory(directory: Path) -> None:
    """Make the rename durable; directories cannot be opened on some platforms (Windows)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see the module docstring).

    Missing parent directories are created.

    :param path: the destination file.
    :param data: its complete new contents.
    :return: ``path`` as a :class:`~pathlib.Path`.
    :raises OSError: if the write fails (the temporary file is removed, ``path`` is left
        as it was).
    """
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        keep_mode: int | None = stat.S_IMODE(os.stat(dest).st_mode)
    except FileNotFoundError:
        keep_mode = None
    fd, tmp = _open_temp(dest)
    try:
        with os.fdopen(fd, "wb") as handle:
            if keep_mode is not None:
                os.fchmod(handle.fileno(), keep_mode)
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_directory(dest.parent)
    return dest


def atomic_write_text(path: PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically, UTF-8 encoded, newlines as given.

    :param path: the destination file.
    :param text: its complete new contents.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: PathLike, obj: Any) -> Path:
    """Write ``obj`` as strict JSON (:func:`dumps_json`) to ``path`` atomically.

    The text is built in full before any file is touched, so a value that cannot be
    serialised raises without creating a temporary file or changing ``path``.

    :param path: the destination file.
    :param obj: the value to write.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    return atomic_write_text(path, dumps_json(obj))


def _reject_constant(token: str) -> float:
    raise ValueError(f"non-finite number {token} (strict JSON has no NaN or Infinity)")


def read_json(path: PathLike) -> Any:
    """Parse a strict JSON file, the inverse of :func:`write_json`.

    :param path: the file to read.
    :return: the parsed value.
    :raises FileNotFoundError: when the file does not exist.
    :raises OSError: when it cannot be read.
    :raises ValueError: when it is not valid UTF-8 strict JSON (``NaN`` and ``Infinity``,
        which Python's ``json`` would accept, are refused).
    """
    text = Path(path).read_text(encoding="utf-8")
    return json.loads(text, parse_constant=_reject_constant)
