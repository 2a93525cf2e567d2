"""Lane arithmetic: one code path for one row in Python floats and for many rows in numpy.

A *lane* holds one scalar quantity for every row of a batch: a Python ``float`` for a single
row, or a float64 array of shape ``(m,)`` for ``m`` rows. Vectors and matrices are (nested)
lists of lanes. The norm algorithms (:mod:`shields.edge`, :mod:`shields.triangle`,
:mod:`shields.simplex`) are written once with ``+ - * /``, comparisons, ``&``, ``|`` and the
few helpers below, so the same function evaluates one row in plain floats (where numpy's
per-call overhead of about a microsecond would dominate) and a batch in numpy. IEEE
arithmetic is correctly rounded in both, and every reduction here is a left-to-right sum, so
the two agree bit for bit.

Rules that keep floats and arrays alike: never use ``~`` (it is ``-2`` on a ``bool``), use
:func:`where` instead of ``if`` on a lane, and divide only by lanes that cannot be 0 (Python
raises ``ZeroDivisionError`` where numpy would return ``inf``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

Lane = Any  # float | np.ndarray of shape (m,), or bool / int lanes of the same shapes
TINY = float(np.finfo(float).tiny)


def where(cond: Lane, a: Lane, b: Lane) -> Lane:
    """``a`` where ``cond`` holds, else ``b`` (``np.where`` for array lanes).

    :param cond: a bool lane.
    :param a: the value where ``cond`` holds.
    :param b: the value elsewhere.
    """
    if cond.__class__ is bool:
        return a if cond else b
    return np.where(cond, a, b)


def positive(a: Lane) -> Lane:
    """``a`` where it is positive, else the smallest normal float (a safe divisor).

    :param a: the lane.
    """
    if a.__class__ is float:
        return a if a > TINY else TINY
    return np.where(a > TINY, a, TINY)


def sqrt_positive(a: Lane) -> Lane:
    """``sqrt(positive(a))`` in one call (a Cholesky pivot, a safe reciprocal root).

    :param a: the lane.
    """
    if a.__class__ is float:
        return math.sqrt(a if a > TINY else TINY)
    return np.sqrt(np.where(a > TINY, a, TINY))


def positive_rsqrt(a: Lane, b: Lane) -> tuple[Lane, Lane, Lane, Lane]:
    """``(p, 1 / sqrt(p), q, 1 / sqrt(q))`` for ``p = positive(a)`` and ``q = positive(b)``, in
    one call (the two sides of a Newton step).

    :param a: the first lane.
    :param b: the second lane, of the same kind.
    """
    if a.__class__ is float:
        p = a if a > TINY else TINY
        q = b if b > TINY else TINY
        return p, 1.0 / math.sqrt(p), q, 1.0 / math.sqrt(q)
    p = np.where(a > TINY, a, TINY)
    q = np.where(b > TINY, b, TINY)
    return p, 1.0 / np.sqrt(p), q, 1.0 / np.sqrt(q)


def narrow(up: Lane, down: Lane, g: Lane, lo: Lane, hi: Lane) -> tuple[Lane, Lane]:
    """The bracket ``[lo, hi]`` of a root moved to ``g``: ``lo = g`` where ``up``, ``hi = g``
    where ``down`` (two :func:`where` in one call).

    :param up: where the root lies above ``g`` (a bool lane).
    :param down: where it lies below ``g``.
    :param g: the new end.
    :param lo: the lower end.
    :param hi: the upper end.
    """
    if up.__class__ is bool:
        return (g if up else lo), (g if down else hi)
    return np.where(up, g, lo), np.where(down, g, hi)


def minimum(a: Lane, b: Lane) -> Lane:
    """The smaller of two finite lanes, elementwise.

    :param a: the first lane.
    :param b: the second.
    """
    if a.__class__ is float and b.__class__ is float:
        return b if b < a else a
    return np.minimum(a, b)


def maximum(a: Lane, b: Lane) -> Lane:
    """The larger of two finite lanes, elementwise.

    :param a: the first lane.
    :param b: the second.
    """
    if a.__class__ is float and b.__class__ is float:
        return b if b > a else a
    return np.maximum(a, b)


def clip01(a: Lane) -> Lane:
    """``a`` clipped to ``[0, 1]``.

    :param a: the lane.
    """
    if a.__class__ is float:
        return 0.0 if a < 0.0 else (1.0 if a > 1.0 else a)
    return np.minimum(np.maximum(a, 0.0), 1.0)  # np.clip costs several times more


def negate(cond: Lane) -> Lane:
    """Logical not of a bool lane.

    :param cond: the bool lane.
    """
    return not cond if cond.__class__ is bool else ~cond


def anywhere(cond: Lane) -> bool:
    """Whether ``cond`` holds for any row.

    :param cond: the bool lane.
    """
    return cond if cond.__class__ is bool else bool(cond.any())


def everywhere(cond: Lane) -> bool:
    """Whether ``cond`` holds for every row.

    :param cond: the bool lane.
    """
    return cond if cond.__class__ is bool else bool(cond.all())


def dot(a: Sequence[Lane], b: Sequence[Lane]) -> Lane:
    """``Σ a_i b_i``, summed left to right (the short cases spelled out for speed).

    :param a: a list of lanes or floats.
    :param b: a list of lanes or floats of the same length.
    """
    n = len(a)
    if n == 3:
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if n == 2:
        return a[0] * b[0] + a[1] * b[1]
    if n == 1:
        return a[0] * b[0]
    if n == 6:  # a packed symmetric 3 x 3 form
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]
    s = a[0] * b[0]
    for i in range(1, n):
        s = s + a[i] * b[i]
    return s


def pairs(v: Sequence[Lane]) -> list[Lane]:
    """The products ``v_i v_k`` for ``k ≤ i``, row by row: with :func:`packed`,
    ``vᵀ M v = dot(packed(M), pairs(v))`` costs one short dot per matrix.

    :param v: a vector of lanes.
    """
    if len(v) == 3:
        a, b, c = v
        return [a * a, b * a, b * b, c * a, c * b, c * c]
    if len(v) == 2:
        a, b = v
        return [a * a, b * a, b * b]
    return [v[i] * v[k] for i in range(len(v)) for k in range(i + 1)]


def packed(M: np.ndarray) -> np.ndarray:
    """The lower triangle of the symmetric ``M (..., n, n)`` as the coefficients of
    :func:`pairs`, off-diagonal entries doubled: shape ``(..., n (n + 1) / 2)``.

    :param M: symmetric matrices, shape ``(..., n, n)``.
    """
    n = M.shape[-1]
    rows, cols = np.tril_indices(n)
    return np.where(rows == cols, 1.0, 2.0) * M[..., rows, cols]


def matvec(M: Sequence[Sequence[Any]], v: Sequence[Lane]) -> list[Lane]:
    """``M v`` for a matrix of floats or lanes.

    :param M: the matrix, a list of rows.
    :param v: the vector of lanes.
    """
    n = len(v)
    if n == 3:  # the short cases spelled out for speed, summed as dot does
        a, b, c = v
        if len(M) == 3:
            r, s, t = M
            return [
                r[0] * a + r[1] * b + r[2] * c,
                s[0] * a + s[1] * b + s[2] * c,
                t[0] * a + t[1] * b + t[2] * c,
            ]
        if len(M) == 6:  # the packed lower triangle of Q(γ) for three ellipsoids in R^3
            r, s, t, u, w, y = M
            return [
                r[0] * a + r[1] * b + r[2] * c,
                s[0] * a + s[1] * b + s[2] * c,
                t[0] * a + t[1] * b + t[2] * c,
                u[0] * a + u[1] * b + u[2] * c,
                w[0] * a + w[1] * b + w[2] * c,
                y[0] * a + y[1] * b + y[2] * c,
            ]
        return [r[0] * a + r[1] * b + r[2] * c for r in M]
    if n == 2:
        a, b = v
        if len(M) == 2:
            r, s = M
            return [r[0] * a + r[1] * b, s[0] * a + s[1] * b]
        if len(M) == 3:
            r, s, t = M
            return [r[0] * a + r[1] * b, s[0] * a + s[1] * b, t[0] * a + t[1] * b]
        return [r[0] * a + r[1] * b for r in M]
    if n == 6:  # a packed symmetric 3 x 3 form, summed as dot does
        a, b, c, d, e, f = v
        if len(M) == 3:
            r, s, t = M
            return [
                r[0] * a + r[1] * b + r[2] * c + r[3] * d + r[4] * e + r[5] * f,
                s[0] * a + s[1] * b + s[2] * c + s[3] * d + s[4] * e + s[5] * f,
                t[0] * a + t[1] * b + t[2] * c + t[3] * d + t[4] * e + t[5] * f,
            ]
        return [r[0] * a + r[1] * b + r[2] * c + r[3] * d + r[4] * e + r[5] * f for r in M]
    return [dot(row, v) for row in M]


def cholesky(A: Sequence[Sequence[Lane]]) -> list[list[Lane]]:
    """Lower-triangular ``L`` with ``L Lᵀ = A`` for a symmetric positive definite ``A`` (only
    its lower triangle is read). A pivot lost to round-off is replaced by a tiny positive one,
    so the factor stays finite.

    :param A: the matrix as rows of its lower triangle (``A[i][k]`` for ``k ≤ i``).
    """
    n = len(A)
    if n == 3:  # spelled out for speed: the same operations in the same order as the loop
        a0, (a1, a2), (a3, a4, a5) = A[0][0], A[1], A[2]
        l0 = sqrt_positive(a0)
        l1 = a1 / l0
        l3 = a3 / l0
        l2 = sqrt_positive(a2 - l1 * l1)
        l4 = (a4 - l3 * l1) / l2
        l5 = sqrt_positive(a5 - l3 * l3 - l4 * l4)
        return [[l0], [l1, l2], [l3, l4, l5]]
    L: list[list[Lane]] = [[0.0] * (i + 1) for i in range(n)]
    for i in range(n):
        for k in range(i + 1):
            s = A[i][k]
            for p in range(k):
                s = s - L[i][p] * L[k][p]
            L[i][k] = sqrt_positive(s) if i == k else s / L[k][k]
    return L


def forward(L: Sequence[Sequence[Lane]], b: Sequence[Lane]) -> list[Lane]:
    """``L⁻¹ b`` for the lower-triangular factor of :func:`cholesky`.

    :param L: the factor.
    :param b: the right-hand side, ``n`` lanes.
    """
    if len(b) == 3:  # spelled out for speed, in the loop's order
        (l0,), (l1, l2), (l3, l4, l5) = L
        y0 = b[0] / l0
        y1 = (b[1] - l1 * y0) / l2
        return [y0, y1, (b[2] - l3 * y0 - l4 * y1) / l5]
    y: list[Lane] = []
    for i in range(len(b)):
        s = b[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y.append(s / L[i][i])
    return y


def backward(L: Sequence[Sequence[Lane]], y: Sequence[Lane]) -> list[Lane]:
    """``L⁻ᵀ y`` for the lower-triangular factor of :func:`cholesky`.

    :param L: the factor.
    :param y: the right-hand side, ``n`` lanes.
    """
    n = len(y)
    if n == 3:  # spelled out for speed, in the loop's order
        (l0,), (l1, l2), (l3, l4, l5) = L
        z2 = y[2] / l5
        z1 = (y[1] - l4 * z2) / l2
        return [(y[0] - l1 * z1 - l3 * z2) / l0, z1, z2]
    z: list[Lane] = [0.0] * n
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * z[k]
        z[i] = s / L[i][i]
    return z


def argmax(a: Sequence[Lane]) -> tuple[Lane, Lane]:
    """``(max, first index of the max)`` of a list of lanes.

    :param a: the lanes.
    """
    best, idx = a[0], 0
    if best.__class__ is float:  # one row: the same comparisons, without where's calls
        if len(a) == 3:  # spelled out for speed
            _, b, c = a
            if b > best:
                best, idx = b, 1
            return (c, 2) if c > best else (best, idx)
        for j in range(1, len(a)):
            if a[j] > best:
                best, idx = a[j], j
        return best, idx
    for j in range(1, len(a)):
        better = a[j] > best
        best = where(better, a[j], best)
        idx = where(better, j, idx)
    return best, idx


def argmin(a: Sequence[Lane]) -> tuple[Lane, Lane]:
    """``(min, first index of the min)`` of a list of lanes.

    :param a: the lanes.
    """
    best, idx = a[0], 0
    if best.__class__ is float:  # one row: the same comparisons, without where's calls
        if len(a) == 3:  # spelled out for speed
            _, b, c = a
            if b < best:
                best, idx = b, 1
            return (c, 2) if c < best else (best, idx)
        for j in range(1, len(a)):
            if a[j] < best:
                best, idx = a[j], j
        return best, idx
    for j in range(1, len(a)):
        better = a[j] < best
        best = where(better, a[j], best)
        idx = where(better, j, idx)
    return best, idx


class Table:
    """Constant arrays indexed by an integer lane: ``pick(j)`` is ``arr[j]`` as nested lists.

    For an ``int`` index it returns precomputed nested lists of Python floats; for an int
    array of ``m`` rows, nested lists of ``(m,)`` lanes.

    :param arr: the table, shape ``(K, ...)``.
    """

    def __init__(self, arr: np.ndarray) -> None:
        self.arr = np.ascontiguousarray(arr, dtype=float)
        self.rows = self.arr.tolist()

    def pick(self, j: Lane) -> Any:
        """``arr[j]`` as nested lists of floats (``int`` index) or of lanes (int array).

        :param j: the index lane.
        """
        if j.__class__ is int:
            return self.rows[j]
        return _nest(np.ascontiguousarray(np.moveaxis(self.arr[j], 0, -1)))


class Tables:
    """Several :class:`Table` indexed by the same integer lane, picked in one call:
    ``pick(j)`` is the tuple of their picks.

    :param arrs: the tables, each of shape ``(K, ...)`` with the same ``K``.
    """

    def __init__(self, *arrs: np.ndarray) -> None:
        self.tables = tuple(Table(a) for a in arrs)
        self.rows = list(zip(*(t.rows for t in self.tables), strict=True))

    def pick(self, j: Lane) -> tuple[Any, ...]:
        """The tuple of ``table.pick(j)``.

        :param j: the index lane.
        """
        if j.__class__ is int:
            return self.rows[j]
        return tuple(t.pick(j) for t in self.tables)


def _nest(a: np.ndarray) -> Any:
    return list(a) if a.ndim == 2 else [_nest(s) for s in a]


def columns(X: np.ndarray) -> list[np.ndarray]:
    """The lanes of the rows ``X (m, n)``: one contiguous ``(m,)`` array per coordinate.

    :param X: the rows.
    """
    return list(np.ascontiguousarray(X.T))


# -- env operations
# The few lane operations the env step of ``safe_exo_env`` needs beyond the ones above, with
# the same dispatch: a Python float for one env, an array for a batch.
def clip(a: Lane, lo: float, hi: float) -> Lane:
    """``a`` clipped to ``[lo, hi]``.

    :param a: the lane.
    :param lo: the lower bound.
    :param hi: the upper bound.
    """
    if a.__class__ is float:
        return lo if a < lo else (hi if a > hi else a)
    return np.minimum(np.maximum(a, lo), hi)  # np.clip costs several times more


def largest(a: Lane) -> float:
    """The largest value over the rows (NaN propagates in a batch).

    :param a: the lane.
    """
    return a if a.__class__ is float else np.maximum.reduce(a)


def all_finite(a: Lane) -> bool:
    """Whether every row is finite.

    :param a: the lane.
    """
    return math.isfinite(a) if a.__class__ is float else bool(np.isfinite(a).all())


def as_flag(cond: Any) -> Lane:
    """A bool lane from a comparison of numpy values: a Python ``bool`` unless it is an array.

    :param cond: a numpy bool or a bool array.
    """
    return cond if cond.__class__ is np.ndarray else bool(cond)


def falses(like: Lane) -> Lane:
    """``False`` in every row of ``like``'s kind.

    :param like: a float lane.
    """
    return False if like.__class__ is float else np.zeros(like.shape, dtype=bool)


def zeros(like: Lane) -> Lane:
    """``0.0`` in every row of ``like``'s kind.

    :param like: a float lane.
    """
    return 0.0 if like.__class__ is float else np.zeros(like.shape)


def int_zeros(like: Lane) -> Lane:
    """Integer ``0`` in every row of ``like``'s kind.

    :param like: a float lane.
    """
    return 0 if like.__class__ is float else np.zeros(like.shape, dtype=np.int64)


def stacked(a: Lane, b: Lane) -> np.ndarray:
    """``(a, b)`` on a last axis: shape ``(2,)`` for floats, ``(m, 2)`` for arrays.

    :param a: the first lane.
    :param b: the second, of the same kind.
    """
    if a.__class__ is float:
        return np.array((a, b))
    out = np.empty((len(a), 2))
    out[:, 0] = a
    out[:, 1] = b
    return out
