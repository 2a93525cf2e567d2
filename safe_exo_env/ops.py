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
        return a if a > b else b

    @staticmethod
    def minimum(a: float, b: float) -> float:
        return a if a < b else b

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        return lo if x < lo else (hi if x > hi else x)

    @staticmethod
    def any(flags: bool | float) -> bool:
        return bool(flags)

    @staticmethod
    def largest(x: float) -> float:
        return x

    @staticmethod
    def flag(flags: Any) -> bool:
        """A flag computed by a numpy function (a numpy bool) as a Python bool."""
        return bool(flags)

    @staticmethod
    def all_finite(a: float) -> bool:
        return math.isfinite(a)

    @staticmethod
    def zeros(like: float) -> float:
        return 0.0

    @staticmethod
    def falses(like: float) -> bool:
        return False

    @staticmethod
    def int_zeros(like: float) -> int:
        return 0

    @staticmethod
    def pair(a: float, b: float) -> np.ndarray:
        """``(a, b)`` as an array of shape ``(2,)``."""
        return np.array((a, b))


class ArrayOps:
    """The operations on numpy arrays with a leading env axis (a batch of envs)."""

    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)

    @staticmethod
    def clip(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
        # Two ufuncs: np.clip costs several times more on short arrays.
        return np.minimum(np.maximum(x, lo), hi)

    @staticmethod
    def any(flags: np.ndarray) -> bool:
        return np.count_nonzero(flags) > 0  # the cheapest reduction of a bool array

    @staticmethod
    def largest(x: np.ndarray) -> float:
        return np.maximum.reduce(x)  # NaN propagates

    @staticmethod
    def flag(flags: np.ndarray) -> np.ndarray:
        return flags

    @staticmethod
    def all_finite(a: np.ndarray) -> bool:
        # One reduction in the common case; the sum of finite values can overflow, so a
        # non-finite sum is settled elementwise.
        return math.isfinite(a @ a) or bool(np.isfinite(a).all())

    @staticmethod
    def zeros(like: np.ndarray) -> np.ndarray:
        return np.zeros(like.shape)

    @staticmethod
    def falses(like: np.ndarray) -> np.ndarray:
        return np.zeros(like.shape, dtype=bool)

    @staticmethod
    def int_zeros(like: np.ndarray) -> np.ndarray:
        return np.zeros(like.shape, dtype=np.int64)

    @staticmethod
    def pair(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(a, b)`` stacked on a last axis, shape ``(N, 2)``."""
        out = np.empty((len(a), 2))
        out[:, 0] = a
        out[:, 1] = b
        return out


#: Operations for one env as Python floats, and for a batch as numpy arrays.
FLOAT = FloatOps()
ARRAY = ArrayOps()
Ops = FloatOps | ArrayOps
