"""The numbers a lane rule reads (:mod:`shields.lanes`): constants in both lane kinds, and
tables indexed by an integer lane.

A rule written once for one row in Python floats and for a batch in numpy columns combines its
lanes with constants (a norm's matrix, the slab's width, the switch's thresholds) and picks rows
of constant tables (the simplex's vertices and faces). Both come here in the lane's kind:

* :func:`in_kinds`: a constant as a Python float for a row of floats and as a read-only 0-d
  float64 array for a batch. Numpy converts a Python float operand on every call, about half
  again the cost of a small array operation; a 0-d float64 array costs what an array operand
  does and gives the same IEEE result, bit for bit (``python -m benchmarks.bench_lanes``). A
  row of floats keeps Python floats, since a 0-d array would make its results numpy scalars.
  A rule indexes the pair with ``lane.__class__ is np.ndarray`` (False for one row, True for a
  batch) in place, not through a helper whose call one env's step would feel, or picks its
  member once where its kind is fixed at construction (the shield's core and estimator).
  :data:`UNIT` holds the numbers many rules share (0, 1 and :data:`TINY`) once.
* :class:`Table` and :class:`Tables`: ``arr[j]`` as nested Python floats for an ``int`` index,
  as nested ``(m,)`` lanes for an int array of ``m`` rows.
"""

from __future__ import annotations

from typing import Any, NamedTuple, TypeVar

import numpy as np

T = TypeVar("T")


def _zero_d(value: Any) -> Any:
    """``value`` with every number a read-only 0-d float64 array (nesting kept)."""
    if isinstance(value, tuple) and hasattr(value, "_fields"):  # a NamedTuple
        return type(value)._make(_zero_d(v) for v in value)
    if isinstance(value, (list, tuple)):
        return type(value)(_zero_d(v) for v in value)
    arr = np.array(value, dtype=float)
    arr.setflags(write=False)
    return arr


def in_kinds(values: T) -> tuple[T, T]:
    """The constants of a lane rule in both lane kinds: ``(values as given, values with every
    number a read-only 0-d float64 array)``, the first for a row of Python floats, the second
    for numpy columns; index it with ``lane.__class__ is np.ndarray`` (module docstring).

    :param values: a float, or a (nested) list, tuple or NamedTuple of floats.
    """
    return values, _zero_d(values)


#: The smallest normal float: a divisor that is safe (``shields.lanes.positive``).
TINY = float(np.finfo(float).tiny)


class Unit(NamedTuple):
    """The numbers many lane rules share.

    :param zero: 0.
    :param one: 1.
    :param tiny: :data:`TINY`.
    """

    zero: Any
    one: Any
    tiny: Any


#: 0, 1 and :data:`TINY` in both lane kinds, held once for every rule.
UNIT = in_kinds(Unit(0.0, 1.0, TINY))


class Table:
    """Constant arrays indexed by an integer lane: ``pick(j)`` is ``arr[j]`` as nested lists.

    For an ``int`` index it returns precomputed nested lists of Python floats; for an int
    array of ``m`` rows, nested lists of ``(m,)`` lanes.

    :param arr: the table, shape ``(K, ...)``.
    """

    def __init__(self, arr: np.ndarray) -> None:
        self.arr = np.ascontiguousarray(arr, dtype=float)
        self.rows = self.arr.tolist()

    def pick(self, j: Any) -> Any:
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

    def pick(self, j: Any) -> tuple[Any, ...]:
        """The tuple of ``table.pick(j)``.

        :param j: the index lane.
        """
        if j.__class__ is int:
            return self.rows[j]
        return tuple(t.pick(j) for t in self.tables)


def _nest(a: np.ndarray) -> Any:
    return list(a) if a.ndim == 2 else [_nest(s) for s in a]
