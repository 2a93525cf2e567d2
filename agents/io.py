"""Atomic file output for results: JSON, CSV, Markdown tables, figures and model archives.

Every writer goes through :func:`atomic_write_bytes`: the data is written to a temporary file in
the destination's own directory (so the final rename never crosses a file system), flushed and
fsynced, then moved over the destination with :func:`os.replace`. A reader therefore sees either
the old file or the complete new one, never a truncated mix, and an interrupted write (an
exception, Ctrl-C) removes its temporary file and leaves the old file untouched.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

TEMP_PREFIX = ".tmp-"


def _file_mode() -> int:
    """The mode ``open()`` would give a new file (0o666 less the umask); mkstemp uses 0o600."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


_FILE_MODE = _file_mode()


@contextlib.contextmanager
def _atomic_file(path: str | os.PathLike[str]) -> Iterator[IO[bytes]]:
    """Yield a binary file that replaces ``path`` only if the ``with`` body completes."""
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=TEMP_PREFIX + dest.name + ".", dir=dest.parent)
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, dest)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see the module docstring); return the path."""
    with _atomic_file(path) as handle:
        handle.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically; return the path."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _jsonable(value: Any) -> Any:
    """Plain-JSON form of ``value``: numpy scalars/arrays to Python, non-finite floats to None.

    Strict JSON has no NaN/inf; writing ``null`` keeps every file readable by any parser.
    """
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def dumps_json(obj: Any) -> str:
    """Strict JSON text (insertion order, indent 2, NaN/inf as null)."""
    return json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as strict JSON to ``path`` atomically."""
    return atomic_write_text(path, dumps_json(obj))


def read_json(path: str | os.PathLike[str]) -> Any:
    """Load a JSON file."""
    with open(path, encoding="utf-8") as handle:
        return json.load(handle)


def csv_text(rows: Sequence[Mapping[str, Any]], fieldnames: Sequence[str]) -> str:
    """CSV text with a header; missing keys become empty cells, None becomes empty."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fieldnames), extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in fieldnames})
    return buffer.getvalue()


def write_csv(
    path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]], fieldnames: Sequence[str]
) -> Path:
    """Write ``rows`` as CSV to ``path`` atomically."""
    return atomic_write_text(path, csv_text(rows, fieldnames))


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table; ``|`` inside cells is escaped."""

    def cell(value: Any) -> str:
        return str(value).replace("|", "\\|")

    lines = [
        "| " + " | ".join(cell(h) for h in headers) + " |",
        "| " + " | ".join("---" for _ in headers) + " |",
    ]
    for row in rows:
        if len(row) != len(headers):
            raise ValueError(
                f"markdown_table: row {list(row)!r} has {len(row)} cells, expected "
                f"{len(headers)} (one per header)"
            )
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(lines) + "\n"


def save_figure(fig: Any, path: str | os.PathLike[str], **savefig_kwargs: Any) -> Path:
    """Save a matplotlib figure atomically (rendered to memory, then replaced into place)."""
    dest = Path(path)
    fmt = savefig_kwargs.pop("format", dest.suffix.lstrip(".") or "png")
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, **savefig_kwargs)
    return atomic_write_bytes(dest, buffer.getvalue())


def save_model(model: Any, path: str | os.PathLike[str]) -> Path:
    """Save an SB3 model archive atomically (SB3 writes straight to the path otherwise)."""
    return atomic_write_bytes(path, model_bytes(model))


def model_bytes(model: Any) -> bytes:
    """The SB3 zip archive of ``model`` as bytes (to ship a model from a worker process)."""
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()
