"""``agents.errors.check_exact_keys``: it refuses exactly the mappings whose keys differ from
the expected ones, and names what is unknown and what is missing."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.errors import AgentInputError, check_exact_keys

KEYS = st.sets(st.sampled_from(["kp", "ki", "kd", "lr", "lambda_init", "d_delay"]))


@given(given_keys=KEYS, expected=KEYS)
def test_refuses_exactly_a_different_key_set_and_names_the_difference(
    given_keys: set[str], expected: set[str]
) -> None:
    if given_keys == expected:
        check_exact_keys("entry", given_keys, expected)
        return
    with pytest.raises(AgentInputError) as info:
        check_exact_keys("entry", given_keys, expected)
    message = str(info.value)
    assert message.startswith("entry: ")
    assert f"unknown keys {sorted(given_keys - expected)}" in message
    assert f"missing keys {sorted(expected - given_keys)}" in message
    assert f"expected {sorted(expected)}" in message
