"""Tests of shields.lane_constants: a rule's constants in both lane kinds, and tables indexed
by an integer lane.

Reference: the same rule with plain Python floats (bit for bit), and numpy indexing.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shields import lane_constants, lanes

PROPS = settings(max_examples=40, deadline=None)


def test_table_picks_by_int_and_by_array() -> None:
    arr = np.arange(24.0).reshape(4, 3, 2)
    table = lane_constants.Table(arr)
    assert table.pick(2) == arr[2].tolist()
    picked = table.pick(np.array([3, 0, 3]))
    for r, j in enumerate([3, 0, 3]):
        assert [[float(v[r]) for v in row] for row in picked] == arr[j].tolist()


def test_tables_pick_like_each_table() -> None:
    a, b = np.arange(24.0).reshape(4, 3, 2), np.arange(8.0).reshape(4, 2)
    tables = lane_constants.Tables(a, b)
    for j in range(4):
        assert tables.pick(j) == (lane_constants.Table(a).pick(j), lane_constants.Table(b).pick(j))
    idx = np.array([3, 0, 3])
    for got, table in zip(
        tables.pick(idx), (lane_constants.Table(a), lane_constants.Table(b)), strict=True
    ):
        np.testing.assert_array_equal(np.array(got), np.array(table.pick(idx)))


class _Pair(NamedTuple):
    scale: float
    offsets: list[float]


@PROPS
@given(
    x=arrays(np.float64, st.integers(1, 40), elements=st.floats(-1e6, 1e6)),
    scale=st.floats(-1e3, 1e3),
    offsets=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=3),
)
def test_constants_of_either_kind_give_the_same_numbers(
    x: np.ndarray, scale: float, offsets: list[float]
) -> None:
    """A rule reads its constants by the lane's kind (in_kinds, indexed by the lane): floats for a
    row of floats (whose results stay Python floats), read-only 0-d float64 arrays for a batch;
    both give what the rule gives with the plain Python floats, bit for bit."""
    kinds = lane_constants.in_kinds(_Pair(scale, offsets))
    floats, arrays_ = kinds
    assert floats == _Pair(scale, offsets)
    assert isinstance(arrays_, _Pair) and isinstance(arrays_.offsets, list)
    leaves = [arrays_.scale, *arrays_.offsets]
    assert all(a.shape == () and a.dtype == np.float64 and not a.flags.writeable for a in leaves)

    def rule(v: lanes.Lane) -> lanes.Lane:
        c = kinds[v.__class__ is np.ndarray]
        out = v * c.scale
        for d in c.offsets:
            out = lanes.where(out > d, out - d, out + d)
        return out

    plain = x * scale
    for d in offsets:
        plain = np.where(plain > d, plain - d, plain + d)
    batch = rule(x)
    assert batch.dtype == np.float64 and batch.shape == x.shape
    np.testing.assert_array_equal(batch, plain)
    rows = [rule(v) for v in x.tolist()]
    assert all(r.__class__ is float for r in rows)
    np.testing.assert_array_equal(np.array(rows), plain)


def test_the_shared_numbers_are_0_1_and_the_smallest_normal_float_in_both_kinds() -> None:
    floats, arrays_ = lane_constants.UNIT
    assert floats == (0.0, 1.0, float(np.finfo(float).tiny))
    assert [float(a) for a in arrays_] == list(floats)
    assert all(a.shape == () and not a.flags.writeable for a in arrays_)
    assert lanes.TINY == lane_constants.TINY
