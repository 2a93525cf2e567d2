"""A synthesis problem: plant polytope, safety spec, backup gain, directions and decay rate.

It is what :func:`shields.synthesize` consumes: built in code, or read by :func:`load_problem`
from a user's TOML file (format below; the guide with a worked example is
``docs/plant-file.md``). The exoskeleton's preset problem lives with the exoskeleton,
``safe_exo_env.exo.paper_problem``.

TOML plant format. The file is read strictly: an unknown key or table, a value of the wrong
type or shape, or a missing required key is a :class:`~shields.errors.PlantSpecError` that
names the key and its table (and suggests the nearest valid key)::

    name = "my-plant"            # optional, default: the file name without ".toml"

    [plant]                      # required; P(s) = (b1 s^{n-1} + ... + bn) / (s^n + ... + an)
    a = [[1.0, 2.0], [3.0, 3.0]] # either box intervals (2)-(3): one [lo, hi] per coefficient
    b = [[0.0, 0.0], [1.0, 2.0]] #   (a and b together, n pairs each; vertices = the corners)
    # ... or explicit vertices (instead of a and b), at least one:
    # vertices = [{ a = [12.0, 4.0], b = [0.0, 4.0] }, { a = [12.0, 12.0], b = [0.0, 12.0] }]

    [backup]                     # required
    k = -1.2                     # required: static output feedback u = k y, non-zero

    [constraints]                # required
    u_max = 1.2                  # required: |u| <= u_max              (29)
    F = [[-1.0, 0.08333]]        # required: |f_i x| <= 1 for each row (28), rows of length n;
                                 #   write F = [] for no state constraint besides (31)

    [synthesis]                  # optional table
    directions = [[1.0, 0.0], [1.0, 12.0]]   # optional: x_j of (32), one ellipsoid each,
                                             #   default: suggest_directions(plant)
    alpha0 = 0.5                             # optional: decay rate of (33), >= 0,
                                             #   default: DEFAULT_ALPHA0 = 0.5

Rows of ``F`` and the directions are in the observable canonical coordinates (4)-(5) of the
plant, ``x1 = y``, ``x2 = ẏ + a1 y - b1 u``, ...; ``safe-exo check-plant FILE`` prints them
in physical terms. :func:`read_plant_file` also says which defaults a file relied on
(:attr:`PlantFile.defaults`), so that the command line can say so.
"""

from __future__ import annotations

import difflib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shields.errors import PlantSpecError
from shields.plant import SafetySpec, UncertainPlant


@dataclass(frozen=True, eq=False)
class SynthesisProblem:
    """Inputs of (30)-(34).

    :param plant: the uncertain plant polytope.
    :param spec: state constraints and input bound.
    :param k: backup output-feedback gain, ``u = k y``.
    :param directions: ``x_j``, shape ``(n_ellipsoids, n)``; one ellipsoid per row.
    :param alpha0: the decay rate that each ellipsoid must certify for the backup loop (33).
    """

    plant: UncertainPlant
    spec: SafetySpec
    k: float
    directions: np.ndarray
    alpha0: float

    def __post_init__(self) -> None:
        n = self.plant.order
        self.spec.check_order(n)
        k = float(self.k)
        if not np.isfinite(k) or k == 0.0:
            raise PlantSpecError(f"backup gain k must be finite and non-zero, got {self.k!r}")
        object.__setattr__(self, "k", k)
        d = np.array(self.directions, dtype=float)
        if d.ndim == 1:
            d = d[None]
        if d.ndim != 2 or d.shape[1] != n or d.shape[0] < 1:
            raise PlantSpecError(
                f"directions must be a list of vectors of length n = {n}, got shape {d.shape}"
            )
        if not np.all(np.isfinite(d)):
            raise PlantSpecError(f"directions must be finite, got {d.tolist()}")
        if np.any(np.all(d == 0.0, axis=1)):  # (a norm would underflow for tiny entries)
            raise PlantSpecError(f"directions must be non-zero vectors, got {d.tolist()}")
        d.setflags(write=False)
        object.__setattr__(self, "directions", d)
        alpha0 = float(self.alpha0)
        if not np.isfinite(alpha0) or alpha0 < 0.0:
            raise PlantSpecError(f"alpha0 must be finite and >= 0, got {self.alpha0!r}")
        object.__setattr__(self, "alpha0", alpha0)

    def to_dict(self) -> dict[str, Any]:
        """The problem as JSON data."""
        return {
            "plant": self.plant.to_dict(),
            "spec": self.spec.to_dict(),
            "k": self.k,
            "directions": self.directions.tolist(),
            "alpha0": self.alpha0,
        }


#: The decay rate of (33) when a plant file's ``[synthesis]`` gives no ``alpha0``.
DEFAULT_ALPHA0 = 0.5

#: Every key of the format, per table ("" is the top level, "plant.vertices" a vertex entry).
TABLE_KEYS: dict[str, tuple[str, ...]] = {
    "": ("name", "plant", "backup", "constraints", "synthesis"),
    "plant": ("a", "b", "vertices"),
    "plant.vertices": ("a", "b"),
    "backup": ("k",),
    "constraints": ("u_max", "F"),
    "synthesis": ("directions", "alpha0"),
}
_TABLES = ("plant", "backup", "constraints", "synthesis")


def suggest_directions(plant: UncertainPlant) -> np.ndarray:
    """Directions ``x_j`` of (32) for a plant file that gives none: the output axis and rest.

    ``e1 = (1, 0, ..., 0)`` is ``y = 1`` with ``x2 = ... = 0``; ``(1, a1, ..., a_{n-1})`` is the
    plant momentarily at rest at ``y = 1`` with no input (every derivative of ``y`` and ``u``
    zero, since ``x_m = y^(m-1) + a1 y^(m-2) + ... + a_{m-1} y - b1 u^(m-2) - ... - b_{m-1} u``),
    at the middle of each coefficient's range. Any non-zero directions give a correct
    certificate, and whether (33) is feasible does not depend on them (``ρ_j`` is free); they
    only choose where ``Ω_c`` reaches furthest. The rest direction is dropped when it is ``e1``.

    :param plant: the uncertain plant.
    :return: ``(n_directions, n)``, one or two rows.
    """
    n = plant.order
    e1 = np.eye(n)[0]
    mid = (plant.a.min(axis=0) + plant.a.max(axis=0)) / 2.0
    rest = np.concatenate([[1.0], mid[: n - 1]])
    return np.array([e1] if np.array_equal(rest, e1) else [e1, rest])


@dataclass(frozen=True, eq=False)
class PlantFile:
    """A plant file as read: its problem, and which documented defaults filled it in.

    :param problem: the synthesis problem the file describes.
    :param defaults: the optional keys the file left out, as ``"table.key"`` (e.g.
        ``"synthesis.alpha0"``), so that a command can say which values it did not choose.
    :param uncertainty: ``"intervals"`` (``a``/``b`` boxes) or ``"vertices"``.
    :param source: where the file came from, for messages.
    """

    problem: SynthesisProblem
    defaults: tuple[str, ...]
    uncertainty: str
    source: str


def _show(value: Any) -> str:
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _kind(value: Any) -> str:
    return "table" if isinstance(value, dict) else type(value).__name__


def _where(table: str) -> str:
    return "top level" if table == "" else f"[{table}]"


class _Reader:
    """Checks one file's structure; every message starts with the file name, once.

    :param source: the file's name, for messages.
    """

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, message: str) -> PlantSpecError:
        return PlantSpecError(f"{self.source}: {message}")

    def check_keys(self, data: dict[str, Any], table: str, label: str | None = None) -> None:
        """Refuse a key the format does not have in ``table``, naming the nearest valid one.

        :param data: the table's contents.
        :param table: the table's name in :data:`TABLE_KEYS`.
        :param label: the name in messages (None: ``table``).
        :raises PlantSpecError: for a key the format does not have.
        """
        valid = TABLE_KEYS[table]
        for key in data:
            if key in valid:
                continue
            where = label or _where(table)
            what = "table" if table == "" and isinstance(data[key], dict) else "key"
            folded = {v.lower(): v for v in valid}
            close = difflib.get_close_matches(key.lower(), list(folded), n=1, cutoff=0.6)
            home = [t for t in _TABLES if key in TABLE_KEYS[t] and t != table]
            if key.lower() in folded:
                hint = f"; did you mean '{folded[key.lower()]}'?"
            elif close:
                hint = f"; did you mean '{folded[close[0]]}'?"
            elif home:
                hint = f"; '{key}' belongs in [{home[0]}]"
            else:
                hint = ""
            raise self.fail(
                f"unknown {what} '{key}' at {where}{hint} (valid: {', '.join(valid)})"
                if table == ""
                else f"unknown key '{key}' in {where}{hint} (valid keys: {', '.join(valid)})"
            )

    def table(self, data: dict[str, Any], name: str, needs: str | None) -> dict[str, Any] | None:
        if name not in data:
            if needs is None:
                return None
            raise self.fail(f"missing table [{name}] (it needs {needs})")
        sec = data[name]
        if not isinstance(sec, dict):
            raise self.fail(f"[{name}] must be a table, got {_show(sec)} ({_kind(sec)})")
        self.check_keys(sec, name)
        return sec

    def required(self, sec: dict[str, Any], key: str, where: str, what: str) -> Any:
        if key not in sec:
            raise self.fail(f"{where} needs a key '{key}' ({what})")
        return sec[key]

    def number(self, value: Any, name: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(f"{name} must be a number, got {_show(value)} ({_kind(value)})")
        if not np.isfinite(value):
            raise self.fail(f"{name} must be a finite number, got {value}")
        return float(value)

    def vector(self, value: Any, name: str, length: int | None) -> list[float]:
        size = "" if length is None else f" of length {length}"
        if not isinstance(value, list) or (length is not None and len(value) != length):
            got = f"{_show(value)} ({_kind(value)}"
            got += f" of length {len(value)})" if isinstance(value, list) else ")"
            raise self.fail(f"{name} must be a list of numbers{size}, got {got}")
        return [self.number(v, f"{name}[{i}]") for i, v in enumerate(value)]

    def rows(self, value: Any, name: str, length: int | None, what: str) -> list[list[float]]:
        if not isinstance(value, list):
            raise self.fail(f"{name} must be a list of {what}, got {_show(value)} ({_kind(value)})")
        if value and not any(isinstance(v, list) for v in value):
            raise self.fail(
                f"{name} must be a list of {what} (a list of lists), got a flat list "
                f"{_show(value)}; write {name.split()[-1]} = [{_show(value)}]"
            )
        return [self.vector(v, f"{name}[{i}]", length) for i, v in enumerate(value)]


def _plant(r: _Reader, sec: dict[str, Any], name: str) -> tuple[UncertainPlant, str]:
    has_box = "a" in sec or "b" in sec
    if has_box and "vertices" in sec:
        raise r.fail("[plant] gives both a/b intervals and vertices; give one of the two")
    if "vertices" in sec:
        verts = sec["vertices"]
        if not isinstance(verts, list) or not verts:
            raise r.fail(
                "[plant] vertices must be a non-empty list of tables { a = [...], b = [...] }, "
                f"got {_show(verts)} ({_kind(verts)})"
            )
        pairs = []
        n: int | None = None
        for i, v in enumerate(verts):
            label = f"[plant] vertices[{i}]"
            if not isinstance(v, dict):
                raise r.fail(f"{label} must be a table {{ a = [...], b = [...] }}, got {_show(v)}")
            r.check_keys(v, "plant.vertices", label)
            a = r.vector(r.required(v, "a", label, "denominator a1..an"), f"{label} a", n)
            n = len(a)
            b = r.vector(r.required(v, "b", label, "numerator b1..bn"), f"{label} b", n)
            pairs.append((a, b))
        return UncertainPlant.from_vertices(pairs, name=name), "vertices"
    a_iv = r.rows(
        r.required(sec, "a", "[plant]", "[lo, hi] of a1..an, or vertices instead"),
        "[plant] a",
        2,
        "[lo, hi] pairs",
    )
    b_iv = r.rows(
        r.required(sec, "b", "[plant]", "[lo, hi] of b1..bn"), "[plant] b", 2, "[lo, hi] pairs"
    )
    return UncertainPlant.from_intervals(a_iv, b_iv, name=name), "intervals"


def plant_file_from_dict(data: dict[str, Any], *, source: str | Path = "<dict>") -> PlantFile:
    """Check and build a plant file from its parsed TOML structure (format in the module doc).

    :param data: the parsed TOML (``tomllib.loads``).
    :param source: the file name used in messages and as the default plant name.
    :raises PlantSpecError: an unknown, missing or mistyped key, or an invalid plant or spec.
    """
    src = str(source)
    r = _Reader(src)
    if not isinstance(data, dict):
        raise r.fail(f"a plant file must be a TOML table, got {_kind(data)}")
    r.check_keys(data, "")
    name = data.get("name", Path(src).stem)
    if not isinstance(name, str):
        raise r.fail(f"name must be a string, got {_show(name)} ({_kind(name)})")
    defaults: list[str] = []
    plant_sec = r.table(data, "plant", "a and b, or vertices")
    backup = r.table(data, "backup", "k = <the backup gain of u = k y>")
    cons = r.table(data, "constraints", "u_max and F")
    syn = r.table(data, "synthesis", None) or {}
    assert plant_sec is not None and backup is not None and cons is not None
    try:
        plant, uncertainty = _plant(r, plant_sec, name)
    except PlantSpecError as exc:
        if str(exc).startswith(src):
            raise
        raise r.fail(f"[plant] {exc}") from exc
    n = plant.order
    k = r.number(r.required(backup, "k", "[backup]", "the gain of u = k y"), "[backup] k")
    u_max = r.number(
        r.required(cons, "u_max", "[constraints]", "the input bound |u| <= u_max"),
        "[constraints] u_max",
    )
    F = r.rows(
        r.required(cons, "F", "[constraints]", "rows f_i of |f_i x| <= 1; F = [] for none"),
        "[constraints] F",
        n,
        f"rows of length n = {n}",
    )
    if "alpha0" in syn:
        alpha0 = r.number(syn["alpha0"], "[synthesis] alpha0")
    else:
        alpha0 = DEFAULT_ALPHA0
        defaults.append("synthesis.alpha0")
    if "directions" in syn:
        directions: Any = r.rows(
            syn["directions"], "[synthesis] directions", n, f"vectors of length n = {n}"
        )
        if not directions:
            raise r.fail("[synthesis] directions must list at least one vector, got []")
    else:
        directions = suggest_directions(plant)
        defaults.append("synthesis.directions")
    try:
        spec = SafetySpec(F=np.reshape(np.array(F, dtype=float), (-1, n)), u_max=u_max)
        problem = SynthesisProblem(
            plant=plant, spec=spec, k=k, directions=directions, alpha0=alpha0
        )
    except PlantSpecError as exc:
        raise r.fail(str(exc)) from exc
    return PlantFile(problem=problem, defaults=tuple(defaults), uncertainty=uncertainty, source=src)


def read_plant_file(path: str | Path) -> PlantFile:
    """Read a TOML plant file (format in this module's docstring).

    :param path: the file.
    :raises PlantSpecError: missing file, invalid TOML, or any error of
        :func:`plant_file_from_dict`.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise PlantSpecError(f"plant file {path} does not exist") from exc
    except IsADirectoryError as exc:
        raise PlantSpecError(f"plant file {path} is a directory, not a TOML file") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlantSpecError(f"{path}: not valid TOML ({exc})") from exc
    return plant_file_from_dict(data, source=path)


def problem_from_dict(data: dict[str, Any], *, source: str | Path = "<dict>") -> SynthesisProblem:
    """The problem of :func:`plant_file_from_dict` (optional keys at their defaults).

    :param data: the parsed TOML structure.
    :param source: the file name used in messages and as the default plant name.
    """
    return plant_file_from_dict(data, source=source).problem


def load_problem(path: str | Path) -> SynthesisProblem:
    """Read a TOML plant file (format in this module's docstring) as a synthesis problem.

    Optional keys take their documented defaults; :func:`read_plant_file` also says which.

    :param path: the file.
    """
    return read_plant_file(path).problem
