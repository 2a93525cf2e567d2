"""Which actions the shields read as proposals: one real number per env, nothing else."""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shields.actions import admissible_actions, as_proposal, as_proposals, batch_proposals
from shields.interface import LinearActionMap


@pytest.mark.parametrize(
    "action",
    [0.25, 1, np.float32(0.25), np.int8(1), [0.25], (0.25,), np.array([[0.25]]), np.array(0.25)],
)
def test_one_real_number_is_one_proposal(action: Any) -> None:
    assert as_proposals(action, 1).tolist() == [float(np.reshape(action, -1)[0])]
    assert as_proposal(action) == float(np.reshape(action, -1)[0])


@given(
    arr=hnp.arrays(
        st.sampled_from([np.float16, np.float32, np.float64, np.int32, np.bool_]),
        st.sampled_from([(1,), (1, 1), (), (2,)]),
    )
)
def test_one_env_reads_what_the_batch_rule_reads(arr: np.ndarray) -> None:
    """The one-env reading (with its fast path for float arrays of shape (1,)) is the batch
    rule's, NaN included."""
    expected = as_proposals(arr, 1).item()
    got = as_proposal(arr)
    assert type(got) is float
    assert got == expected or (math.isnan(got) and math.isnan(expected))


@pytest.mark.parametrize(
    "action",
    [True, np.array([True]), 1j, "0.5", Fraction(1, 2), None, [0.1, 0.2], [], [[0.1, 0.2]]],
    ids=["bool", "bool-array", "complex", "str", "fraction", "none", "two", "empty", "row"],
)
def test_anything_else_is_not_a_proposal(action: Any) -> None:
    assert np.isnan(as_proposals(action, 1)).all()
    assert math.isnan(as_proposal(action))


@given(
    num=st.integers(1, 6),
    values=st.data(),
)
def test_a_batch_is_read_only_in_the_shapes_n_and_n_by_1(num: int, values: st.DataObject) -> None:
    arr = values.draw(hnp.arrays(np.float64, st.sampled_from([(num,), (num, 1)])))
    np.testing.assert_array_equal(as_proposals(arr, num), arr.reshape(num))
    if num > 1:
        assert np.isnan(as_proposals(arr.reshape(1, num), num)).all()
        assert np.isnan(as_proposals(arr[:-1], num)).all()


@settings(max_examples=300, deadline=None)
@given(
    low=st.floats(-3.0, 0.0),
    width=st.floats(0.0, 6.0),
    scale=st.floats(0.05, 20.0) | st.floats(-20.0, -0.05),
    offset=st.floats(-2.0, 2.0),
    u_max=st.floats(0.01, 10.0),
    probes=st.lists(st.floats(-10.0, 10.0), max_size=20),
)
def test_admissible_actions_is_exactly_the_valid_set(
    low, width, scale, offset, u_max, probes
) -> None:
    """Oracle: ``low ≤ a ≤ high`` and ``|fl(scale·a + offset)| ≤ ū``, at random actions and at
    the interval's ends and their float neighbours."""
    high = low + width
    a_lo, a_hi = admissible_actions(low, high, LinearActionMap(scale, offset), u_max)

    def valid(a: float) -> bool:
        return low <= a <= high and abs(a * scale + offset) <= u_max

    candidates = list(probes)
    for end in (a_lo, a_hi, low, high):
        if math.isfinite(end):
            candidates += [end, math.nextafter(end, -math.inf), math.nextafter(end, math.inf)]
    for a in candidates:
        assert (a_lo <= a <= a_hi) == valid(a), (a, a_lo, a_hi)


@given(num=st.integers(1, 6), extra=st.integers(1, 3))
def test_a_batch_of_another_count_is_a_value_error(num: int, extra: int) -> None:
    good = np.linspace(-1.0, 1.0, num)
    np.testing.assert_array_equal(batch_proposals(good, num), good)
    np.testing.assert_array_equal(batch_proposals(good[:, None], num), good)
    for bad in (np.zeros(num + extra), np.zeros((num, 2)), np.zeros((1, num + extra)), 0.3):
        with pytest.raises(ValueError, match=f"for {num} envs"):
            batch_proposals(bad, num)
    nan = batch_proposals(np.array([np.nan] * num), num)  # well formed: unsafe, not an error
    assert np.isnan(nan).all()
