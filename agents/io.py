"""Result files of the tooling: CSV and Markdown tables, figures and model archives.

Every writer renders its file in memory first and hands the bytes to
:func:`shields.fileio.atomic_write_bytes`, the project's one atomic write (temp file in the same
directory, fsync, ``os.replace``; new files get ``open()``'s mode). JSON goes through
:func:`shields.fileio.write_json`.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from shields.fileio import atomic_write_bytes, atomic_write_text


def csv_text(rows: Sequence[Mapping[str, Any]], fieldnames: Sequence[str]) -> str:
    """CSV text with a header; missing keys and ``None`` become empty cells.

    :param rows: one mapping per row; keys not in ``fieldnames`` are ignored.
    :param fieldnames: the columns, in order.
    :return: the CSV text.
    """
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fieldnames), extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in fieldnames})
    return buffer.getvalue()


def write_csv(
    path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]], fieldnames: Sequence[str]
) -> Path:
    """Write ``rows`` as CSV (:func:`csv_text`) to ``path`` atomically.

    :param path: the destination file.
    :param rows: one mapping per row.
    :param fieldnames: the columns, in order.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    return atomic_write_text(path, csv_text(rows, fieldnames))


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table; ``|`` inside cells is escaped.

    :param headers: the column titles.
    :param rows: the cells, one sequence per row, as many as ``headers``.
    :return: the table, one line per row, with a final newline.
    :raises ValueError: if a row has another number of cells than ``headers``.
    """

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
    """Save a matplotlib figure atomically (rendered to memory, then replaced into place).

    :param fig: a matplotlib ``Figure``.
    :param path: the destination; its suffix gives the format unless ``format`` is given.
    :param savefig_kwargs: further keyword arguments of ``Figure.savefig`` (e.g. ``dpi``).
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    dest = Path(path)
    fmt = savefig_kwargs.pop("format", dest.suffix.lstrip(".") or "png")
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, **savefig_kwargs)
    return atomic_write_bytes(dest, buffer.getvalue())


def model_bytes(model: Any) -> bytes:
    """The SB3 zip archive of ``model`` as bytes (to ship a model from a worker process).

    :param model: a stable-baselines3 model.
    :return: the archive ``model.save`` would write.
    """
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def save_model(model: Any, path: str | os.PathLike[str]) -> Path:
    """Save an SB3 model archive atomically (SB3 writes straight to the path otherwise).

    :param model: a stable-baselines3 model.
    :param path: the destination ``.zip``.
    :return: ``path`` as a :class:`~pathlib.Path`.
    """
    return atomic_write_bytes(path, model_bytes(model))


def check_out_dir(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """Refuse an output folder that cannot be used, before any work starts.

    :param path: the folder the command will write into (created later if missing).
    :param option: the command-line option that named it, for the message.
    :return: ``path`` as a :class:`Path`.
    :raises AgentInputError: ``path`` is an existing file, lies under a file, or its nearest
        existing folder is not writable.
    """
    from agents.errors import AgentInputError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise AgentInputError(f"{option} {path} is a file; give a folder to write into")
    parent = path
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise AgentInputError(f"{option} {path} cannot be created: {parent} is a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise AgentInputError(f"{option} {path} cannot be written: {parent} is not writable")
    return path
