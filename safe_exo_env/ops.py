"""The few non-arithmetic elementwise operations of the functional core, on floats or arrays.

Every rule of :mod:`safe_exo_env.dynamics` and :mod:`safe_exo_env.functional` is written once,
with ``+ - * /``, ``abs``, comparisons, ``&``, ``|`` and the operations below, so the same
function runs on a batch of envs (numpy arrays with a leading env axis, :data:`ARRAY`) and on
one env as plain Python floats (:data:`FLOAT`), which is how the single env stays cheap: a numpy
call on a 1-element array costs about as much as forty float operations.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class FloatOps:
    """The operations on Python floats and bools (one env)."""

    @staticmethod
    def maximum(a: float, b: float) -> float:
        """The larger of two floats.

        :param a: a value.
        :param b: another value.
        """
        return a if a > b else b

    @staticmethod
    def minimum(a: float, b: float) -> float:
        """The smaller of two floats.

        :param a: a value.
        :param b: another value.
        """
        return a if a < b else b

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        """``x`` clipped to ``[lo, hi]``.

        :param x: the value.
        :param lo: lower bound.
        :param hi: upper bound.
        """
        return lo if x < lo else (hi if x > hi else x)

    @staticmethod
    def any(flags: bool | float) -> bool:
        """Whether a flag is set.

        :param flags: a flag (or a cost: non-zero is set).
        """
        return bool(flags)

    @staticmethod
    def largest(x: float) -> float:
        """The largest value: the value itself for one env.

        :param x: the value.
        """
        return x

    @staticmethod
    def flag(flags: Any) -> bool:
        """A flag computed by a numpy function (a numpy bool) as a Python bool.

        :param flags: the numpy flag.
        """
        return bool(flags)

    @staticmethod
    def all_finite(a: float) -> bool:
        """Whether the value is finite.

        :param a: the value.
        """
        return math.isfinite(a)

    @staticmethod
    def zeros(like: float) -> float:
        """``0.0``.

        :param like: a value of the env (unused).
        """
        return 0.0

    @staticmethod
    def falses(like: float) -> bool:
        """``False``.

        :param like: a value of the env (unused).
        """
        return False

    @staticmethod
    def int_zeros(like: float) -> int:
        """``0``.

        :param like: a value of the env (unused).
        """
        return 0

    @staticmethod
    def pair(a: float, b: float) -> np.ndarray:
        """``(a, b)`` as an array of shape ``(2,)``.

        :param a: the first entry.
        :param b: the second entry.
        """
        return np.array((a, b))


class ArrayOps:
    """The operations on numpy arrays with a leading env axis (a batch of envs)."""

    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)

    @staticmethod
    def clip(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
        """``x`` clipped to ``[lo, hi]`` elementwise.

        :param x: the values.
        :param lo: lower bound.
        :param hi: upper bound.
        """
        # Two ufuncs: np.clip costs several times more on short arrays.
        return np.minimum(np.maximum(x, lo), hi)

    @staticmethod
    def any(flags: np.ndarray) -> bool:
        """Whether any flag is set.

        :param flags: flags (or costs: non-zero is set), one per env.
        """
        return np.count_nonzero(flags) > 0  # the cheapest reduction of a bool array

    @staticmethod
    def largest(x: np.ndarray) -> float:
        """The largest value over the envs (NaN propagates).

        :param x: the values.
        """
        return np.maximum.reduce(x)  # NaN propagates

    @staticmethod
    def flag(flags: np.ndarray) -> np.ndarray:
        """The flags as they are (already an array).

        :param flags: the flags.
        """
        return flags

    @staticmethod
    def all_finite(a: np.ndarray) -> bool:
        """Whether every value is finite.

        :param a: the values.
        """
        # One reduction in the common case; the sum of finite values can overflow, so a
        # non-finite sum is settled elementwise.
        return math.isfinite(a @ a) or bool(np.isfinite(a).all())

    @staticmethod
    def zeros(like: np.ndarray) -> np.ndarray:
        """Float zeros of the shape of ``like``.

        :param like: an array of the batch.
        """
        return np.zeros(like.shape)

    @staticmethod
    def falses(like: np.ndarray) -> np.ndarray:
        """``False`` flags of the shape of ``like``.

        :param like: an array of the batch.
        """
        return np.zeros(like.shape, dtype=bool)

    @staticmethod
    def int_zeros(like: np.ndarray) -> np.ndarray:
        """Integer zeros of the shape of ``like``.

        :param like: an array of the batch.
        """
        return np.zeros(like.shape, dtype=np.int64)

    @staticmethod
    def pair(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(a, b)`` stacked on a last axis, shape ``(N, 2)``.

        :param a: the first entries.
        :param b: the second entries.
        """
        out = np.empty((len(a), 2))
        out[:, 0] = a
        out[:, 1] = b
        return out


#: Operations for one env as Python floats, and for a batch as numpy arrays.
FLOAT = FloatOps()
ARRAY = ArrayOps()
Ops = FloatOps | ArrayOps
