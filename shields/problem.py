"""A synthesis problem: plant polytope, safety spec, backup gain, directions and decay rate.

It is what :func:`shields.synthesize` consumes: built in code, or read by :func:`load_problem`
from a user's TOML file (format below). The exoskeleton's preset problem lives with the
exoskeleton, ``safe_exo_env.exo.paper_problem``.

TOML plant format::

    name = "my-plant"            # optional

    [plant]                      # either box intervals (2)-(3): one [lo, hi] per coefficient
    a = [[1.0, 2.0], [3.0, 3.0]]
    b = [[0.0, 0.0], [1.0, 2.0]]
    # ... or explicit vertices (instead of a/b):
    # vertices = [{ a = [12.0, 4.0], b = [0.0, 4.0] }, { a = [12.0, 12.0], b = [0.0, 12.0] }]

    [backup]
    k = -1.2                     # static output feedback u = k y

    [constraints]
    u_max = 1.2                  # |u| <= u_max              (29)
    F = [[-1.0, 0.08333]]        # |f_i x| <= 1 for each row  (28), may be []

    [synthesis]
    directions = [[1.0, 0.0], [1.0, 12.0]]   # x_j of (32), one ellipsoid each
    alpha0 = 0.5                             # decay rate of (33), default DEFAULT_ALPHA0
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shields.errors import PlantSpecError
from shields.plant import SafetySpec, UncertainPlant

#: Decay rate of (33) when a plant file gives none.
DEFAULT_ALPHA0 = 0.5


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
        if np.any(np.linalg.norm(d, axis=1) == 0.0):
            raise PlantSpecError(f"directions must be non-zero vectors, got {d.tolist()}")
        d.setflags(write=False)
        object.__setattr__(self, "directions", d)
        alpha0 = float(self.alpha0)
        if not np.isfinite(alpha0) or alpha0 < 0.0:
            raise PlantSpecError(f"alpha0 must be finite and >= 0, got {self.alpha0!r}")
        object.__setattr__(self, "alpha0", alpha0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "plant": self.plant.to_dict(),
            "spec": self.spec.to_dict(),
            "k": self.k,
            "directions": self.directions.tolist(),
            "alpha0": self.alpha0,
        }


def _section(data: dict[str, Any], name: str, path: Path) -> dict[str, Any]:
    sec = data.get(name)
    if not isinstance(sec, dict):
        raise PlantSpecError(f"{path}: missing table [{name}]")
    return sec


def _key(sec: dict[str, Any], key: str, table: str, path: Path) -> Any:
    if key not in sec:
        raise PlantSpecError(f"{path}: table [{table}] needs a key '{key}'")
    return sec[key]


def problem_from_dict(data: dict[str, Any], *, source: str | Path = "<dict>") -> SynthesisProblem:
    """Build a problem from the parsed TOML structure documented in this module."""
    path = Path(source)
    name = str(data.get("name", path.stem))
    plant_sec = _section(data, "plant", path)
    try:
        if "vertices" in plant_sec:
            verts = [(v["a"], v["b"]) for v in plant_sec["vertices"]]
            plant = UncertainPlant.from_vertices(verts, name=name)
        else:
            plant = UncertainPlant.from_intervals(
                _key(plant_sec, "a", "plant", path), _key(plant_sec, "b", "plant", path), name=name
            )
        cons = _section(data, "constraints", path)
        F = cons.get("F", [])
        spec = SafetySpec(
            F=np.reshape(np.array(F, dtype=float), (-1, plant.order)),
            u_max=_key(cons, "u_max", "constraints", path),
        )
        syn = _section(data, "synthesis", path)
        return SynthesisProblem(
            plant=plant,
            spec=spec,
            k=_key(_section(data, "backup", path), "k", "backup", path),
            directions=_key(syn, "directions", "synthesis", path),
            alpha0=syn.get("alpha0", DEFAULT_ALPHA0),
        )
    except PlantSpecError as exc:
        raise PlantSpecError(f"{path}: {exc}") from exc
    except (KeyError, TypeError, ValueError) as exc:
        raise PlantSpecError(f"{path}: malformed plant file ({exc!r})") from exc


def load_problem(path: str | Path) -> SynthesisProblem:
    """Read a TOML plant file (format in this module's docstring)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise PlantSpecError(f"plant file {path} does not exist") from exc
    except tomllib.TOMLDecodeError as exc:
        raise PlantSpecError(f"{path}: not valid TOML ({exc})") from exc
    return problem_from_dict(data, source=path)
