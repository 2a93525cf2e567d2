"""Lane linear algebra: dot products, matrix-vector products, Cholesky factor, triangular
solves and quadratic forms (the norms' and the slab's).

The same lane arithmetic as :mod:`shields.lanes` (one row in Python floats, many in numpy
columns, bit for bit alike). The ``n = 3`` cases are written out: the general norm at batch 1
(``python -m benchmarks.bench_norms``, "general" rows) costs about twice as much through the
loops.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shields.lanes import Lane, sqrt_positive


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
