"""Lane arithmetic: one code path for one row in Python floats and for many rows in numpy.

A *lane* holds one scalar quantity for every row of a batch: a Python ``float`` for a single
row, or a float64 array of shape ``(m,)`` for ``m`` rows. Vectors and matrices are (nested)
lists of lanes (their factorisations: :mod:`shields.lane_algebra`). The norm algorithms
(:mod:`shields.edge`, :mod:`shields.triangle`, :mod:`shields.simplex`) and the shield's core
(:mod:`shields.logic`, :mod:`shields.estimator`) are written once with ``+ - * /``,
comparisons, ``&``, ``|`` and the few helpers below, so the same function evaluates one row in
plain floats (where numpy's per-call overhead of about a microsecond would dominate) and a
batch in numpy. IEEE arithmetic is correctly rounded in both, and every reduction here is a
left-to-right sum, so the two agree bit for bit. The constants a rule combines its lanes with
come in the lane's kind too (:mod:`shields.lane_constants`).

Rules that keep floats and arrays alike: never use ``~`` (it is ``-2`` on a ``bool``), use
:func:`where` instead of ``if`` on a lane, and divide only by lanes that cannot be 0 (Python
raises ``ZeroDivisionError`` where numpy would return ``inf``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from shields.lane_constants import TINY as TINY  # lanes.TINY, as before
from shields.lane_constants import UNIT

Lane = Any  # float | np.ndarray of shape (m,), or bool / int lanes of the same shapes
# the array branches' constants, as 0-d arrays (see shields.lane_constants)
_ZERO, _ONE, _TINY = UNIT[True]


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
    return np.where(a > _TINY, a, _TINY)


def sqrt_positive(a: Lane) -> Lane:
    """``sqrt(positive(a))`` in one call (a Cholesky pivot, a safe reciprocal root).

    :param a: the lane.
    """
    if a.__class__ is float:
        return math.sqrt(a if a > TINY else TINY)
    return np.sqrt(np.where(a > _TINY, a, _TINY))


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
    p = np.where(a > _TINY, a, _TINY)
    q = np.where(b > _TINY, b, _TINY)
    return p, _ONE / np.sqrt(p), q, _ONE / np.sqrt(q)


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
    return np.minimum(np.maximum(a, _ZERO), _ONE)  # np.clip costs several times more


def negate(cond: Lane) -> Lane:
    """Logical not of a bool lane.

    :param cond: the bool lane.
    """
    return not cond if cond.__class__ is bool else ~cond


def anywhere(cond: Lane) -> bool:
    """Whether ``cond`` holds for any row.

    :param cond: the bool lane.
    """
    # count_nonzero is one C call; ndarray.any() goes through numpy's Python-level _methods
    return cond if cond.__class__ is bool else np.count_nonzero(cond) > 0


def everywhere(cond: Lane) -> bool:
    """Whether ``cond`` holds for every row.

    :param cond: the bool lane.
    """
    return cond if cond.__class__ is bool else np.count_nonzero(cond) == cond.size


def constant(like: Lane, value: float) -> Lane:
    """``value`` in every row of a lane of ``like``'s kind and shape.

    :param like: the lane whose kind and shape to take.
    :param value: the number."""
    return value if like.__class__ is float else np.full(like.shape, value)


def finite(a: Lane) -> Lane:
    """Whether ``a`` is finite, elementwise (a bool lane).

    :param a: the lane."""
    return math.isfinite(a) if a.__class__ is float else np.isfinite(a)


def clip(a: Lane, lo: Lane, hi: Lane) -> Lane:
    """``a`` clipped to ``[lo, hi]`` (``min(max(a, lo), hi)``; NaN stays NaN).

    :param a: the lane.
    :param lo: the lower end.
    :param hi: the upper end.
    """
    return minimum(maximum(a, lo), hi)


def select(mask: Lane | None, new: Lane, old: Lane) -> Lane:
    """``new`` where ``mask`` holds, else ``old``; ``new`` everywhere for ``mask=None`` (as a
    lane of ``old``'s kind and shape).

    Lanes are replaced, never written in place, so ``new`` itself is returned where it is
    already that lane (an array of ``old``'s shape and type, for ``mask=None``).

    :param mask: a bool lane, or None for every row.
    :param new: the value where ``mask`` holds.
    :param old: the value elsewhere.
    """
    if old.__class__ is not np.ndarray:
        return new
    if mask is None:
        if new.__class__ is np.ndarray and new.shape == old.shape and new.dtype == old.dtype:
            return new
        return np.where(True, new, old)
    return np.where(mask, new, old)


def lane_like(value: Any, like: Lane) -> Lane:
    """``value`` as a lane of the kind of ``like``: a Python float, or a new float64 array of
    ``like``'s shape (broadcast).

    :param value: a number, or an array that broadcasts to ``like``.
    :param like: the lane whose kind and shape to take.
    """
    if like.__class__ is not np.ndarray:
        return float(value)
    if value.__class__ is np.ndarray and value.shape == like.shape:  # the common case
        return value.astype(float)  # a copy, as below, without broadcast_to's overhead
    return np.array(np.broadcast_to(np.asarray(value, dtype=float), like.shape))


def rounded(a: Lane, dtype: np.dtype) -> Lane:
    """``a`` rounded to ``dtype`` and back to float64 (what an env receives as that type).

    :param a: the lane.
    :param dtype: the type to round to.
    """
    if a.__class__ is float:
        return float(dtype.type(a))
    return a.astype(dtype).astype(float)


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


def columns(X: np.ndarray) -> list[np.ndarray]:
    """The lanes of the rows ``X (m, n)``: one contiguous ``(m,)`` array per coordinate.

    :param X: the rows.
    """
    return list(np.ascontiguousarray(X.T))


# -- env operations
# The few lane operations the env step of ``safe_exo_env`` needs beyond the ones above, with
# the same dispatch: a Python float for one env, an array for a batch.
def largest(a: Lane) -> float:
    """The largest value over the rows (NaN propagates in a batch).

    :param a: the lane.
    """
    return a if a.__class__ is float else np.maximum.reduce(a)


def all_finite(a: Lane) -> bool:
    """Whether every row is finite.

    :param a: the lane.
    """
    return math.isfinite(a) if a.__class__ is float else everywhere(np.isfinite(a))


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
