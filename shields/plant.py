"""Uncertain SISO plants (1)-(5), their observable canonical form, and the safety spec (28)-(29).

A plant is strictly proper and of order ``n``::

    P(s) = (b1 s^{n-1} + ... + bn) / (s^n + a1 s^{n-1} + ... + an)

Its coefficients are uncertain: the true ``(a, b)`` lies in a polytope given by its vertices,
either all corners of a box of intervals (2)-(3) or an explicit list (e.g. one stiffness that
moves two coefficients together). Everything here is plain numpy over a leading vertex axis.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shields.errors import PlantSpecError


def _as_matrix(name: str, value: Any, *, ndim: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise PlantSpecError(f"{name} must be numeric, got {value!r}") from exc
    if arr.ndim == ndim - 1:
        arr = arr[None]
    if arr.ndim != ndim:
        raise PlantSpecError(f"{name} must have {ndim} dimensions, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlantSpecError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def canonical_form(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observable canonical realisation (4)-(5) of ``b(s)/a(s)``, batched over leading axes.

    ``A = [[-a1, 1, 0, ...], [-a2, 0, 1, ...], ..., [-an, 0, ..., 0]]``, ``bu = b``,
    ``c0 = [1, 0, ..., 0]``. In these coordinates ``x1 = y``.

    :param a: denominator coefficients ``(..., n)``.
    :param b: numerator coefficients ``(..., n)``.
    :return: ``(A (..., n, n), bu (..., n), c0 (n,))``.
    """
    a = np.asarray(a, dtype=float)
    n = a.shape[-1]
    A = np.zeros((*a.shape[:-1], n, n))
    A[..., :, 0] = -a
    A[..., np.arange(n - 1), np.arange(1, n)] = 1.0
    c0 = np.zeros(n)
    c0[0] = 1.0
    return A, np.array(b, dtype=float), c0


@dataclass(frozen=True, eq=False)
class UncertainPlant:
    """A polytope of plant coefficient vectors, stored by its vertices.

    :param a: denominator coefficients at each vertex, shape ``(n_vertices, n)``.
    :param b: numerator coefficients at each vertex, shape ``(n_vertices, n)``.
    :param name: a label used in messages and files.
    """

    a: np.ndarray
    b: np.ndarray
    name: str = "plant"
    _A: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        a = _as_matrix("a", self.a, ndim=2)
        b = _as_matrix("b", self.b, ndim=2)
        if a.shape[1] < 1:
            raise PlantSpecError(f"plant order must be at least 1, got a of shape {a.shape}")
        if b.shape != a.shape:
            raise PlantSpecError(
                f"b must have the same shape as a (n_vertices, n) = {a.shape}, got {b.shape}"
            )
        for i, bi in enumerate(b):
            if not np.any(bi != 0.0):
                raise PlantSpecError(
                    f"numerator at vertex {i} is zero (b = {bi.tolist()}): the input has no "
                    "effect on the output, so no output-feedback backup can act"
                )
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        A, _, _ = canonical_form(a, b)
        A.setflags(write=False)
        object.__setattr__(self, "_A", A)

    # -- constructors -------------------------------------------------------------------------
    @classmethod
    def from_intervals(
        cls,
        a_bounds: Sequence[Sequence[float]],
        b_bounds: Sequence[Sequence[float]],
        *,
        name: str = "plant",
    ) -> UncertainPlant:
        """Box uncertainty (2)-(3): ``a_i in [lo, hi]``, ``b_j in [lo, hi]``; vertices = corners.

        Degenerate intervals (``lo == hi``) add no corners.

        :param a_bounds: ``n`` pairs ``(lo, hi)`` for ``a1..an``.
        :param b_bounds: ``n`` pairs ``(lo, hi)`` for ``b1..bn``.
        :param name: a name for messages and files.
        :raises PlantSpecError: for bounds that are not ``(lo, hi)`` pairs with ``lo <= hi``,
            counts that differ, or a numerator that can be zero.
        """
        a_iv = _as_matrix("a_bounds", a_bounds, ndim=2)
        b_iv = _as_matrix("b_bounds", b_bounds, ndim=2)
        for label, iv in (("a_bounds", a_iv), ("b_bounds", b_iv)):
            if iv.shape[1] != 2:
                raise PlantSpecError(f"{label} must be a list of (lo, hi) pairs, got {iv.tolist()}")
            for i, (lo, hi) in enumerate(iv):
                if lo > hi:
                    raise PlantSpecError(
                        f"{label}[{i}] has lower bound {lo} above upper bound {hi}"
                    )
        if a_iv.shape[0] != b_iv.shape[0]:
            raise PlantSpecError(
                f"a_bounds has {a_iv.shape[0]} intervals but b_bounds has {b_iv.shape[0]}; a "
                "strictly proper plant of order n needs n of each (pad b with (0, 0))"
            )
        for j, (lo, hi) in enumerate(b_iv):
            if lo <= 0.0 <= hi and not np.any(np.delete(b_iv, j, axis=0) != 0.0):
                raise PlantSpecError(
                    f"numerator can be zero: b_bounds[{j}] = ({lo}, {hi}) contains 0 and all "
                    "other numerator coefficients are zero"
                )
        choices = [np.unique(iv) for iv in np.vstack([a_iv, b_iv])]
        corners = np.array(list(itertools.product(*choices)))
        n = a_iv.shape[0]
        return cls(a=corners[:, :n], b=corners[:, n:], name=name)

    @classmethod
    def from_vertices(
        cls, vertices: Sequence[tuple[Sequence[float], Sequence[float]]], *, name: str = "plant"
    ) -> UncertainPlant:
        """An explicit list of vertices ``[(a, b), ...]``.

        :param vertices: the coefficient vectors ``(a, b)`` of each vertex.
        :param name: a name for messages and files.
        :raises PlantSpecError: for no vertices, vertices of other orders, or ones that are
            not ``(a, b)`` pairs.
        """
        if len(vertices) == 0:
            raise PlantSpecError("vertices must list at least one (a, b) pair, got []")
        try:
            a = [v[0] for v in vertices]
            b = [v[1] for v in vertices]
        except (TypeError, IndexError, KeyError) as exc:
            raise PlantSpecError(f"vertices must be (a, b) pairs, got {vertices!r}") from exc
        lengths = {len(x) for x in a} | {len(x) for x in b}
        if len(lengths) != 1:
            raise PlantSpecError(
                f"every a and b must have the same length n, got lengths {sorted(lengths)}"
            )
        return cls(a=a, b=b, name=name)

    # -- properties ---------------------------------------------------------------------------
    @property
    def order(self) -> int:
        """Plant order ``n``."""
        return int(self.a.shape[1])

    @property
    def n_vertices(self) -> int:
        """Number of vertices of the box."""
        return int(self.a.shape[0])

    @property
    def c0(self) -> np.ndarray:
        """The output row ``c0 = (1, 0, ..., 0)``."""
        c0 = np.zeros(self.order)
        c0[0] = 1.0
        return c0

    @property
    def A(self) -> np.ndarray:
        """Open-loop state matrices at the vertices, ``(n_vertices, n, n)``, (4)."""
        return self._A

    def closed_loop(self, k: float) -> np.ndarray:
        """Closed-loop vertices ``Ac_i = A_i + b_i k c0`` of the backup ``u = k y`` (27).

        :param k: the backup gain.
        """
        Ac = self._A.copy()
        Ac[:, :, 0] += k * self.b
        return Ac

    def to_dict(self) -> dict[str, Any]:
        """The plant as JSON data (:meth:`from_dict` reads it)."""
        return {"name": self.name, "a": self.a.tolist(), "b": self.b.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> UncertainPlant:
        """Inverse of :meth:`to_dict`.

        :param data: ``{"name", "a", "b"}``.
        """
        return cls(a=data["a"], b=data["b"], name=str(data.get("name", "plant")))

    def same_polytope(self, other: UncertainPlant, *, atol: float = 1e-9) -> bool:
        """True when both plants have the same vertex set (in any order).

        :param other: the other plant.
        :param atol: absolute tolerance per coefficient.
        """
        if self.a.shape != other.a.shape:
            return False
        mine = np.hstack([self.a, self.b])
        theirs = np.hstack([other.a, other.b])
        return all(np.min(np.abs(theirs - row).max(axis=1)) <= atol for row in mine) and all(
            np.min(np.abs(mine - row).max(axis=1)) <= atol for row in theirs
        )

    def contains(self, a: Sequence[float], b: Sequence[float], *, tol: float = 1e-9) -> bool:
        """Whether ``(a, b)`` lies in the convex hull of the vertices (a small LP, offline use).

        :param a: denominator coefficients ``(n,)``.
        :param b: numerator coefficients ``(n,)``.
        :param tol: tolerance of the LP's equality residual, relative to ``max(1, |(a, b)|)``.
        """
        from scipy.optimize import linprog

        point = np.concatenate([np.asarray(a, float), np.asarray(b, float)])
        V = np.hstack([self.a, self.b]).T
        A_eq = np.vstack([V, np.ones((1, V.shape[1]))])
        b_eq = np.concatenate([point, [1.0]])
        res = linprog(np.zeros(V.shape[1]), A_eq=A_eq, b_eq=b_eq, bounds=(0, None))
        if res.status != 0:
            return False
        scale = max(1.0, float(np.abs(point).max()))
        return bool(np.abs(A_eq @ res.x - b_eq).max() <= tol * scale)


@dataclass(frozen=True, eq=False)
class SafetySpec:
    """State constraints ``|f_i x| <= 1`` (28) and input bound ``|u| <= u_max`` (29).

    :param F: constraint rows ``f_i``, shape ``(m, n)`` (may be empty, ``(0, n)``).
    :param u_max: the actuator limit ``ū > 0``.
    """

    F: np.ndarray
    u_max: float

    def __post_init__(self) -> None:
        F = _as_matrix("F", self.F, ndim=2)
        object.__setattr__(self, "F", F)
        u_max = float(self.u_max)
        if not np.isfinite(u_max) or u_max <= 0.0:
            raise PlantSpecError(f"u_max must be finite and > 0, got {self.u_max!r}")
        object.__setattr__(self, "u_max", u_max)

    def check_order(self, n: int) -> None:
        """Refuse a spec whose rows do not have length ``n``.

        :param n: the plant order.
        :raises PlantSpecError: if the rows of ``F`` do not have ``n`` columns.
        """
        if self.F.shape[1] != n:
            raise PlantSpecError(
                f"constraint rows F must have n = {n} columns (the plant order), "
                f"got shape {self.F.shape}"
            )

    def to_dict(self) -> dict[str, Any]:
        """The spec as JSON data (:meth:`from_dict` reads it)."""
        return {"F": self.F.tolist(), "u_max": self.u_max}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SafetySpec:
        """Inverse of :meth:`to_dict`.

        :param data: ``{"F", "u_max"}``.
        """
        return cls(F=data["F"], u_max=data["u_max"])
