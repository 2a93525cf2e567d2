"""The field kinds read from a dataclass's annotations, and the check that holds fields to them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shields.field_kinds import check_field_kinds, check_kind, field_kinds


class _Piece:
    pass


@dataclass(frozen=True)
class _Settings:
    rate: float = 1.0
    limit: float | None = None
    on: bool = False
    maybe: bool | None = None
    mode: str = "a"
    piece: _Piece | None = None
    names: tuple[str, ...] = ()
    anything: Any = None


class _Refused(ValueError):
    pass


def test_kinds_are_read_from_the_annotations_and_generics_and_any_are_left_out() -> None:
    assert field_kinds(_Settings) == {
        "rate": (float, False),
        "limit": (float, True),
        "on": (bool, False),
        "maybe": (bool, True),
        "mode": (str, False),
        "piece": (_Piece, True),
    }


@pytest.mark.parametrize(
    ("kind", "good", "bad"),
    [
        (float, [0, -3, 2.5, np.float32(1.5), np.int64(2), float("nan")], ["1.0", True, [1.0], 1j]),
        (bool, [True, False, np.bool_(True)], [1, 0.0, "false", None, [True]]),
        (str, ["backup"], [1, b"backup", None]),
        (_Piece, [_Piece()], [object(), "piece"]),
    ],
)
def test_a_value_of_its_kind_passes_and_any_other_is_refused_by_name(kind, good, bad) -> None:
    for value in good:
        check_kind("x", value, kind, False, _Refused)
    for value in bad:
        with pytest.raises(_Refused, match=rf"^x must be .*, got .* \({type(value).__name__}\)$"):
            check_kind("x", value, kind, False, _Refused)


def test_none_passes_only_where_the_annotation_allows_it() -> None:
    check_kind("x", None, float, True, _Refused)
    with pytest.raises(_Refused, match="x must be a real number, got None"):
        check_kind("x", None, float, False, _Refused)
    with pytest.raises(_Refused, match="x must be True or False or None, got 'no'"):
        check_kind("x", "no", bool, True, _Refused)


@given(
    field=st.sampled_from(sorted(field_kinds(_Settings))),
    value=st.one_of(st.text(max_size=3), st.lists(st.integers(), max_size=2), st.just(object())),
)
def test_check_field_kinds_refuses_a_wrong_kind_in_any_field(field, value) -> None:
    kind, _ = field_kinds(_Settings)[field]
    settings = _Settings(**{field: value})
    if not isinstance(value, kind):  # none of these values is a number or a bool
        with pytest.raises(_Refused, match=f"^{field} must be"):
            check_field_kinds(settings, _Refused)
    else:
        check_field_kinds(settings, _Refused)
    check_field_kinds(_Settings(), _Refused)  # the defaults are of their kinds
