"""Which actions a shield may pass: the admissible interval, and proposals read as numbers.

A proposal passes only when it is one finite real number ``a`` in the action box whose force
``fl(scale·a + offset)`` lies in ``[−ū, ū]``. :func:`admissible_actions` computes that set once,
at construction, as an interval exact to the float, so that the per-step test is one chained
comparison; :func:`as_proposals` reads whatever a policy returned as one float per env, NaN
where it is not one real number (so it fails that comparison and the backup is applied).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from shields.errors import ShieldConfigError
from shields.interface import LinearActionMap


def action_bounds(space: gym.Space) -> tuple[float, float]:
    """``(low, high)`` of a one-dimensional Box action space.

    :param space: the env's (single) action space.
    :raises ShieldConfigError: for any other space (a SISO shield has one input).
    """
    if not isinstance(space, gym.spaces.Box) or int(np.prod(space.shape)) != 1:
        raise ShieldConfigError(
            f"a SISO shield needs a one-dimensional Box action space, got {space!r}"
        )
    return float(space.low.reshape(-1)[0]), float(space.high.reshape(-1)[0])


def _float_key(x: float) -> int:
    """An integer that orders floats as ``<`` does (``-0.0`` and ``0.0`` alike)."""
    bits = struct.unpack("<Q", struct.pack("<d", x))[0]
    return bits if bits < 1 << 63 else -(bits & 0x7FFF_FFFF_FFFF_FFFF)


def _key_float(key: int) -> float:
    bits = key if key >= 0 else (-key) | (1 << 63)
    return struct.unpack("<d", struct.pack("<Q", bits))[0]


def _first_true(pred: Callable[[float], bool], lo: float, hi: float) -> float:
    """The least float in ``[lo, hi]`` where the monotone ``pred`` holds (``pred(hi)`` holds)."""
    i, j = _float_key(lo), _float_key(hi)
    while i < j:  # about 64 halvings of the float line
        mid = (i + j) // 2
        if pred(_key_float(mid)):
            j = mid
        else:
            i = mid + 1
    return _key_float(j)


def admissible_actions(
    low: float, high: float, action_map: LinearActionMap, u_max: float
) -> tuple[float, float]:
    """The set ``[a_lo, a_hi]`` of actions in ``[low, high]`` whose force
    ``fl(scale·a + offset)`` lies in ``[−ū, ū]``, exact to the float (``(inf, −inf)`` if empty).

    Float rounding of ``scale·a + offset`` is monotone in ``a``, so these actions form an
    interval, found by bisection over the floats; one chained comparison then decides a
    proposal's validity exactly as ``|to_u(a)| ≤ ū`` does.

    :param low: lower end of the action box.
    :param high: upper end of the action box.
    :param action_map: action → force map.
    :param u_max: the largest admissible ``|u|`` (the certificate's ``ū``).
    """
    scale, offset = float(action_map.scale), float(action_map.offset)
    big = float(np.finfo(float).max)

    def force(a: float) -> float:
        return a * scale + offset

    if scale > 0.0:
        lo = _first_true(lambda a: force(a) >= -u_max, -big, big)
        hi = -_first_true(lambda a: force(-a) <= u_max, -big, big)
    else:
        lo = _first_true(lambda a: force(a) <= u_max, -big, big)
        hi = -_first_true(lambda a: force(-a) >= -u_max, -big, big)
    lo, hi = max(lo, low), min(hi, high)
    if not (lo <= hi and -u_max <= force(lo) <= u_max and -u_max <= force(hi) <= u_max):
        return math.inf, -math.inf
    return lo, hi


def as_proposals(actions: Any, num_envs: int) -> np.ndarray:
    """The proposals as ``num_envs`` floats, or all NaN (so: unsafe, the backup is applied).

    A proposal is one real number per env, of shape ``(num_envs,)`` or ``(num_envs, 1)``
    (for one env also a plain number): integers and floats of any precision, numpy scalars,
    lists, tuples and arrays. Anything else is not one: booleans, complex numbers, strings,
    ``Fraction`` or other objects, another shape (e.g. a ``(1, N)`` row for ``N`` envs) or a
    wrong size. Both wrappers read actions through this one rule.

    :param actions: what the policy returned.
    :param num_envs: the number of envs (1 for a single env).
    """
    try:
        arr = np.asarray(actions)
        shape_ok = arr.shape in ((num_envs,), (num_envs, 1)) or (num_envs == 1 and arr.ndim == 0)
        if shape_ok and arr.dtype.kind in "fiu":
            return arr.astype(float).reshape(num_envs)
    except (TypeError, ValueError):
        pass
    return np.full(num_envs, np.nan)


def batch_proposals(actions: Any, num_envs: int) -> np.ndarray:
    """:func:`as_proposals` for a vector env, which first refuses a batch whose count does not
    match the envs: that is a programming error, not an unsafe proposal (Gymnasium's vector
    envs raise too). A batch of shape ``(num_envs,)`` is accepted for a one-dimensional action
    space as well as ``(num_envs, 1)``; within a well-formed batch, NaN, out-of-box and
    non-numeric entries stay unsafe proposals (the backup is applied).

    :param actions: what the policy returned.
    :param num_envs: the number of envs.
    :raises ValueError: when the batch has another shape than ``(num_envs,)`` or
        ``(num_envs, 1)``.
    """
    try:
        shape = np.shape(actions)
    except ValueError:  # a ragged nesting: no shape, so no count to match
        shape = None
    if shape not in ((num_envs,), (num_envs, 1)):
        raise ValueError(
            f"the vector shield got actions of shape {shape} for {num_envs} envs; expected "
            f"({num_envs},) or ({num_envs}, 1)"
        )
    return as_proposals(actions, num_envs)


def as_proposal(action: Any) -> float:
    """:func:`as_proposals` for one env, as a Python float (NaN where it is not one number).

    :param action: what the policy returned.
    """
    # The common case, a float array of shape (1,), without as_proposals' conversions; the
    # value is the same (a float16/32/64 converts to a Python float exactly).
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
        return float(action[0])
    return as_proposals(action, 1).item()
