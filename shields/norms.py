"""The quadratic norm (15) and the composite quadratic norm (19)-(21), exact and fast.

``‖x‖_q = sqrt(xᵀ Q⁻¹ x)`` (15). For ``Q_1, ..., Q_N ≻ 0`` the composite norm (19)-(21) is

    ‖x‖_c² = min_{γ ∈ simplex} xᵀ Q(γ)⁻¹ x,    Q(γ) = Σ_j γ_j Q_j,

whose unit ball is the convex hull of the ellipsoids ``{x : xᵀ Q_j⁻¹ x ≤ 1}`` (Hu & Lin 2003)
and whose dual norm is the support function ``h(v) = max_j sqrt(vᵀ Q_j v)``. Evaluation uses
no solver:

* one ellipsoid left: ``|L⁻¹ x|²`` with the Cholesky factor ``L`` (the vertex stage of
  :mod:`shields.simplex`);
* two: the exact edge solution of :mod:`shields.edge` (closed form in the plane, bracketed
  Newton otherwise);
* three or more: the active-set search of :mod:`shields.simplex` (with the dual point of
  :mod:`shields.triangle` for a face of three in ``R^3``), stopped by its duality-gap
  certificate, so every value returned is ``f(γ)`` at a feasible ``γ`` (never below the norm
  beyond round-off).

All three are lane arithmetic (:mod:`shields.lanes`): fewer than :attr:`CompositeNorm.scalar_rows`
rows are evaluated one by one in Python floats, more as numpy columns, by the same functions.
Ellipsoids contained in another one (``Q_j ⪯ Q_k``) never change the hull; they are dropped
at construction (their weight is reported as 0). Accuracy is to a few ulps times the condition
number of the ``Q_j`` as long as ``xᵀ Q_j⁻¹ x`` is a normal float (``|x|`` roughly within
1e-150 .. 1e150 of the ellipsoids' scale); ``benchmarks/bench_norms.py`` measures speed.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular

from shields.edge import closed_form_applies, edge_parameters, edge_value, edge_weight
from shields.errors import CertificateError, InvalidStateError
from shields.lane_algebra import matvec
from shields.lane_constants import in_kinds
from shields.lanes import all_finite, columns
from shields.simplex import TRIANGLE_ROUNDS, Simplex, refine

_SYM_RTOL = 1e-9  # asymmetry tolerated (relative to the largest entry) before symmetrising
_COND_MAX = 1e12  # beyond this condition number 1e-9 accuracy cannot be promised
# Rows below which Python floats beat numpy columns (numpy costs about 1 µs per operation
# whatever the batch; measured by benchmarks/bench_norms.py).
# A pair off the plane's closed form iterates Newton per row, which floats do for up to about
# 40 rows faster than columns (16 vertices in n = 3: 70 µs in floats against 190 µs).
_SCALAR_ROWS = {"single": 12, "pair": 12, "pair_newton": 40, "general": 48}


def _quiet() -> np.errstate:
    """Column lanes of rows that a stage does not select may overflow harmlessly (their results
    are discarded by ``where``); keep numpy from warning about them."""
    return np.errstate(over="ignore", invalid="ignore", divide="ignore")


def _matrix(Q: ArrayLike, name: str) -> np.ndarray:
    """Validate one ellipsoid matrix and return a symmetrised float64 copy."""
    try:
        arr = np.array(Q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CertificateError(f"{name} must be a numeric (n, n) matrix, got {Q!r}") from exc
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
        raise CertificateError(f"{name} must be a square (n, n) matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CertificateError(f"{name} must be finite, got {arr.tolist()}")
    scale = float(np.max(np.abs(arr)))
    asym = float(np.max(np.abs(arr - arr.T)))
    if asym > _SYM_RTOL * scale:
        raise CertificateError(
            f"{name} must be symmetric: max |{name} - {name}ᵀ| = {asym:.3g} exceeds "
            f"{_SYM_RTOL:g} x max |{name}| = {_SYM_RTOL * scale:.3g}"
        )
    arr = 0.5 * (arr + arr.T)
    eig = np.linalg.eigvalsh(arr)
    if not eig[0] > eig[-1] / _COND_MAX:
        raise CertificateError(
            f"{name} must be positive definite (condition number below {_COND_MAX:g}); its "
            f"eigenvalues range from {eig[0]:.6g} to {eig[-1]:.6g}"
        )
    return arr


def _states(X: ArrayLike, n: int, name: str = "X") -> np.ndarray:
    """``X`` as a finite float64 array whose last axis has length ``n``."""
    try:
        arr = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidStateError(f"{name} must be numeric of shape (..., {n}), got {X!r}") from exc
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise InvalidStateError(
            f"{name} must have shape (..., {n}) to match the {n}-dimensional norm, got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidStateError(f"{name} must be finite; the norm of a NaN/inf vector is undefined")
    return arr


def quadratic_norm(X: ArrayLike, Q: ArrayLike) -> np.ndarray:
    """Quadratic norm (15), ``sqrt(xᵀ Q⁻¹ x)``, by a Cholesky solve.

    :param X: states ``(..., n)``.
    :param Q: the ellipsoid matrix ``(n, n)``, symmetric positive definite.
    :return: norms of shape ``(...)`` (a float for a single vector).
    :raises CertificateError: ``Q`` is malformed; :class:`InvalidStateError` for bad ``X``.
    """
    Qm = _matrix(Q, "Q")
    n = Qm.shape[0]
    Xa = _states(X, n)
    Y = solve_triangular(np.linalg.cholesky(Qm), Xa.reshape(-1, n).T, lower=True)
    return np.sqrt(np.einsum("im,im->m", Y, Y)).reshape(Xa.shape[:-1])[()]


def _lmax(Linv: np.ndarray, Qj: np.ndarray) -> float:
    """Largest eigenvalue of ``L⁻¹ Q_j L⁻ᵀ``: ``≤ 1`` iff ``Q_j ⪯ L Lᵀ``."""
    return float(np.linalg.eigvalsh(Linv @ Qj @ Linv.T)[-1])


class CompositeNorm:
    """Composite quadratic norm (19)-(21) of the ellipsoids ``Q_1, ..., Q_N``.

    :param Q: the matrices ``Q_j``, each ``(n, n)``, symmetric (to 1e-9 relative, then
        symmetrised) and positive definite.
    :param method: ``"auto"`` drops contained ellipsoids and uses the fast paths described in
        the module docstring; ``"general"`` runs the simplex search on all ``N`` ellipsoids
        without its exact edge stage (a cross-check and a benchmark baseline).
    :raises CertificateError: naming the offending ``Q[j]`` and why.
    """

    Q: tuple[np.ndarray, ...]
    n: int
    n_ellipsoids: int

    def __init__(self, Q: Sequence[ArrayLike], method: Literal["auto", "general"] = "auto") -> None:
        if isinstance(Q, np.ndarray) and Q.ndim == 2:
            raise CertificateError(
                f"Q must be a sequence of (n, n) matrices; got one 2-D array of shape {Q.shape} "
                "(wrap a single matrix in a list)"
            )
        if method not in ("auto", "general"):
            raise CertificateError(f"method must be 'auto' or 'general', got {method!r}")
        try:
            mats = [_matrix(Qj, f"Q[{j}]") for j, Qj in enumerate(Q)]
        except TypeError as exc:
            raise CertificateError(f"Q must be a sequence of (n, n) matrices, got {Q!r}") from exc
        if not mats:
            raise CertificateError("Q must hold at least one (n, n) matrix, got none")
        n = mats[0].shape[0]
        for j, Qj in enumerate(mats):
            if Qj.shape != (n, n):
                raise CertificateError(
                    f"Q[{j}] has shape {Qj.shape} but Q[0] has shape {(n, n)}; all must match"
                )
            Qj.setflags(write=False)
        self.Q = tuple(mats)
        self.n = n
        self.n_ellipsoids = len(mats)
        Linv = [solve_triangular(np.linalg.cholesky(Qj), np.eye(n), lower=True) for Qj in mats]
        keep = _undominated(mats, Linv) if method == "auto" else list(range(len(mats)))
        self._mode = "general"
        if method == "auto" and len(keep) == 2:
            a, b = keep
            lam, V = np.linalg.eigh(Linv[a] @ mats[b] @ Linv[a].T)
            if lam[-1] <= 1.0 or lam[0] >= 1.0:  # containment hidden by round-off
                keep = [a] if lam[-1] <= 1.0 else [b]
            else:
                self._mode = "pair"  # w = T x diagonalises both; γ is the weight of Q_a
                self._T, self._lam = V.T @ Linv[a], lam
                self._closed = closed_form_applies(lam)
                # (T, the edge parameters) in both lane kinds (shields.lane_constants)
                edge = edge_parameters(lam, self._closed).tolist()
                self._pair = in_kinds((self._T.tolist(), edge))
        if method == "auto" and len(keep) == 1:
            self._mode = "single"
        self._keep = keep
        self._Qs = np.stack([mats[j] for j in keep])
        self._Lt = np.stack([np.linalg.cholesky(mats[j]).T for j in keep])  # h(v)² = |Lᵀv|²
        self._Linv = np.stack([Linv[j] for j in keep])  # xᵀ Q_j⁻¹ x = |L_j⁻¹ x|²
        if self._mode != "pair":
            self._simplex = Simplex([mats[j] for j in keep], edges=method == "auto")
        #: Batches of fewer rows are evaluated row by row in Python floats.
        newton = self._mode == "pair" and not self._closed
        self.scalar_rows = _SCALAR_ROWS["pair_newton" if newton else self._mode]
        # only the search's unselected column lanes can overflow
        self._quiet = _quiet if self._mode == "general" else contextlib.nullcontext

    # ----------------------------------------------------------------------------- core
    def _solve(self, x: list[Any]) -> tuple[Any, list[Any]]:
        """``(‖x‖_c², γ* over the kept ellipsoids)`` for lanes ``x`` (one row of floats, or
        one ``(m,)`` column per coordinate)."""
        if self._mode == "pair":
            T, edge = self._pair[x[0].__class__ is np.ndarray]
            w = matvec(T, x)
            g = edge_weight(w, edge, self._closed)
            return edge_value(w, edge, g)[0], [g, 1.0 - g]
        S, few = self._simplex, _SCALAR_ROWS["general"]
        f, *gam, open_, j0, k = S.vertex(x)
        # A row of floats runs each stage on itself (refine would have nothing to merge) and
        # returns as soon as one settles it.
        row = open_ is True
        if S.edges and open_ is not False:
            if row:
                f, *gam, open_ = S.edge(x, j0, k)
            else:
                f, *gam, open_ = refine(S.edge, open_, x, (f, *gam, open_), j0, k, few=few)
        for _ in range(TRIANGLE_ROUNDS if S.triangles and open_ is not False else 0):
            if row:
                f, *gam, open_ = S.triangle(x, *gam)
            else:
                f, *gam, open_ = refine(S.triangle, open_, x, (f, *gam, open_), *gam, few=few)
            if open_ is False:
                break
        if open_ is False:
            return f, gam
        f, *gam = S.faces(x, *gam) if row else refine(S.faces, open_, x, (f, *gam), *gam, few=few)
        return f, gam

    def _squared(self, x: list[Any]) -> Any:
        """``‖x‖_c²`` for lanes ``x`` (the value of :meth:`_solve` alone)."""
        if self._mode == "pair":
            T, edge = self._pair[x[0].__class__ is np.ndarray]
            w = matvec(T, x)
            return edge_value(w, edge, edge_weight(w, edge, self._closed))[0]
        return self._solve(x)[0]

    def _squared_columns(self, X: np.ndarray) -> np.ndarray:
        """``‖x‖_c²`` for the rows ``X (m, n)``, evaluated as numpy columns."""
        return self._squared(columns(X))

    def _squared_rows(self, X: np.ndarray) -> np.ndarray:
        """``‖x‖_c²`` of each row of the finite ``X (m, n)``."""
        if X.shape[0] < self.scalar_rows:
            return np.array([self._squared(row) for row in X.tolist()], dtype=float)
        if X.shape[0] == 0:
            return np.empty(0)
        with self._quiet():
            return self._squared_columns(X)

    def _weights_rows(self, X: np.ndarray) -> np.ndarray:
        """``γ*`` over the kept ellipsoids, ``(m, len(keep))``."""
        if X.shape[0] == 0:
            return np.empty((0, len(self._keep)))
        with self._quiet():
            gam = self._solve(columns(X))[1]
        return np.stack([np.broadcast_to(np.asarray(g, dtype=float), X.shape[:1]) for g in gam], 1)

    # ----------------------------------------------------------------------------- API
    def _rows(self, X: ArrayLike, name: str = "X") -> tuple[np.ndarray, tuple[int, ...]]:
        arr = _states(X, self.n, name)
        return np.ascontiguousarray(arr.reshape(-1, self.n)), arr.shape[:-1]

    def __call__(self, X: ArrayLike) -> np.ndarray:
        """Composite norm (21) of each row: ``(..., n) -> (...)`` (a float for one vector).

        :param X: the vectors, ``(..., n)``.
        :return: their norms, ``(...)``.
        """
        Xm, batch = self._rows(X)
        return np.sqrt(self._squared_rows(Xm)).reshape(batch)[()]

    def squared(self, X: ArrayLike) -> np.ndarray:
        """``‖x‖_c²``, the composite Lyapunov function ``V_c`` (19): ``(..., n) -> (...)``.

        :param X: states ``(..., n)``.
        """
        Xm, batch = self._rows(X)
        return self._squared_rows(Xm).reshape(batch)[()]

    def weights(self, X: ArrayLike) -> np.ndarray:
        """An optimal ``γ*`` of (19) for each row, ``(..., N)`` (any vertex is optimal at x = 0).

        :param X: states ``(..., n)``.
        """
        Xm, batch = self._rows(X)
        out = np.zeros((Xm.shape[0], self.n_ellipsoids))
        out[:, self._keep] = self._weights_rows(Xm)
        return out.reshape(*batch, self.n_ellipsoids)

    def gradient(self, X: ArrayLike) -> np.ndarray:
        """``∇‖x‖_c = Q(γ*)⁻¹ x / ‖x‖_c``, ``(..., n)``; at ``x = 0`` it returns the
        subgradient 0.

        :param X: states ``(..., n)``.
        """
        Xm, batch = self._rows(X)
        Qg = np.einsum("mj,jab->mab", self._weights_rows(Xm), self._Qs)
        z = np.linalg.solve(Qg, Xm[:, :, None])[:, :, 0]
        r = np.sqrt(np.einsum("ma,ma->m", Xm, z))
        return (z / np.where(r > 0.0, r, 1.0)[:, None]).reshape(*batch, self.n)

    def dual(self, V: ArrayLike) -> np.ndarray:
        """Dual norm, the support function of the unit ball: ``max_j sqrt(vᵀ Q_j v)``.

        :param V: directions ``(..., n)``.
        """
        Vm, batch = self._rows(V, "V")
        U = np.einsum("jab,mb->mja", self._Lt, Vm)
        return np.sqrt(np.einsum("mja,mja->mj", U, U).max(axis=1)).reshape(batch)[()]

    def largest(self, X: np.ndarray) -> float:
        """``max_i ‖x_i‖_c`` over the rows of ``X (m, n)``, exact, evaluating few rows.

        Each kept ellipsoid's own norm bounds the composite norm from above: ``‖x‖_c² ≤
        xᵀ Q_j⁻¹ x``, the value of (19) at a vertex of the simplex. So the rows are taken in
        decreasing order of ``min_j xᵀ Q_j⁻¹ x`` and the search stops at the first row whose bound
        (widened by a few ulps of rounding) does not exceed the largest norm found: every row
        skipped has a norm no larger. On the shield's vertex estimates, whose norms are close,
        one or two of sixteen rows are evaluated.

        :param X: states, ``(m, n)`` float64, ``m ≥ 1``.
        :raises InvalidStateError: for a shape other than ``(m, n)`` or a non-finite ``X``.
        """
        if X.ndim != 2 or X.shape[1] != self.n or X.shape[0] == 0:
            raise InvalidStateError(f"largest needs X of shape (m, {self.n}), got {X.shape}")
        if not np.isfinite(X).all():
            raise InvalidStateError("X must be finite; largest got a NaN/inf row")
        Y = np.einsum("jab,mb->mja", self._Linv, X)
        bound = np.einsum("mja,mja->mj", Y, Y).min(axis=1)
        if self._mode == "single":
            return math.sqrt(float(bound.max()))
        bounds, rows, best = bound.tolist(), X.tolist(), 0.0
        with self._quiet():
            for i in np.argsort(-bound).tolist():
                if bounds[i] * (1.0 + 1e-12) <= best:
                    break
                best = max(best, self._squared(rows[i]))
        return math.sqrt(best)

    def row(self, x: list[float]) -> float:
        """Hot path: the norm of one finite state given as a list of Python floats (no check).

        :param x: the state's ``n`` coordinates.
        """
        return math.sqrt(self._squared(x))

    def squared_lanes(self, x: list[Any]) -> Any:
        """Hot path: ``‖x‖_c²`` of lanes (:mod:`shields.lanes`), no check: one row as ``n``
        Python floats, or many rows as ``n`` finite ``(m,)`` float64 columns.

        :param x: the state's ``n`` coordinates.
        """
        with self._quiet():
            return self._squared(x)

    def into(self, X: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Hot path: norms of the rows of ``X (m, n)`` (float64) written into ``out (m,)``.

        Only shapes and finiteness are checked; no other validation or copy is made.

        :param X: states, ``(m, n)`` float64.
        :param out: the result, ``(m,)`` float64.
        :raises InvalidStateError: for shapes that do not fit, or a row that is not finite.
        """
        m = X.shape[0]
        if X.shape != (m, self.n) or out.shape != (m,):
            raise InvalidStateError(
                f"into needs X of shape (m, {self.n}) and out of shape (m,), got X {X.shape} "
                f"and out {out.shape}"
            )
        if m < self.scalar_rows:
            squared, sqrt = self._squared, math.sqrt
            for i, row in enumerate(X.tolist()):
                if not all(map(math.isfinite, row)):
                    raise InvalidStateError(f"X must be finite, got row {i}: {row}")
                out[i] = sqrt(squared(row))
            return out
        if not all_finite(X):
            raise InvalidStateError("X must be finite; into got a NaN/inf row")
        with self._quiet():
            np.sqrt(self._squared_columns(X), out=out)
        return out

    def __repr__(self) -> str:
        return f"CompositeNorm(n={self.n}, n_ellipsoids={self.n_ellipsoids}, mode={self._mode!r})"


def _undominated(mats: list[np.ndarray], Linv: list[np.ndarray]) -> list[int]:
    """Indices of the ellipsoids not inside another one (ties keep the lowest index)."""
    N = len(mats)
    inside = [[j != k and _lmax(Linv[k], mats[j]) <= 1.0 for k in range(N)] for j in range(N)]
    return [
        j
        for j in range(N)
        if not any(inside[j][k] and (not inside[k][j] or k < j) for k in range(N))
    ]
