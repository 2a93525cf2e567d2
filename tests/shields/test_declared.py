"""Declarations against the interface a shield would use (:mod:`shields.declared`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from safe_exo_env.env import SafeExoEnv
from shields.declared import Declaration, all_limits, conflict, interface_difference
from shields.interface import LinearActionMap


def test_a_more_conservative_interface_is_no_conflict() -> None:
    own = SafeExoEnv().shield_interface()
    wider = SafeExoEnv(kh_range=(2.0, 14.0)).shield_interface().plant
    careful = dataclasses.replace(own, plant=wider, u_max=1.0, starts_at_rest=False)
    decl = Declaration("the env", own, 0.02)
    assert conflict(own, decl) is None and conflict(careful, decl) is None
    assert conflict(own, Declaration("the env", None, None)) is None  # nothing to compare


def test_each_less_conservative_piece_is_named() -> None:
    own = dataclasses.replace(SafeExoEnv().shield_interface(), starts_at_rest=False)
    decl = Declaration("sub-env 3", own, 0.02)
    narrower = SafeExoEnv(kh_range=(5.0, 12.0)).shield_interface().plant
    for change, words in [
        ({"dt": 0.05}, "sub-env 3's dt attribute says the control period is 0.02 s"),
        ({"plant": narrower}, "does not contain"),
        ({"u_max": 1.3}, "u_max=1.3 but sub-env 3's actuator limit is u_max=1.2"),
        ({"starts_at_rest": True}, "starts at rest but sub-env 3 does not declare it"),
        ({"reset_state_key": "x0"}, "reset_state_key='x0'"),
    ]:
        assert words in conflict(dataclasses.replace(own, **change), decl)
    assert "control interface says" in conflict(
        own, Declaration("e", own.__class__(**{**vars(own), "dt": 0.04}), None)
    )


def test_every_declared_limit_is_kept_once_in_order() -> None:
    a = SafeExoEnv().shield_interface()
    b = SafeExoEnv(y_max=0.5).shield_interface()
    decls = [Declaration("sub-env 0", a, 0.02), Declaration("sub-env 1", b, 0.02)]
    rows = all_limits(dataclasses.replace(a, limits=None), decls)
    np.testing.assert_array_equal(rows, [a.limits[0], a.limits[1], b.limits[0]])
    assert all_limits(dataclasses.replace(a, limits=None), []) is None


def test_interface_difference_names_the_first_differing_field() -> None:
    a = SafeExoEnv().shield_interface()
    assert interface_difference(a, SafeExoEnv().shield_interface()) is None
    other_plant = SafeExoEnv(kh_range=(4.0, 13.0)).shield_interface()
    assert interface_difference(a, other_plant) == "plant"
    for field, value in [
        ("action_map", LinearActionMap(2.0)),
        ("dt", 0.05),
        ("u_max", 1.5),
        ("limits", None),
        ("reset_state_key", None),
        ("starts_at_rest", False),
        ("certificate", None),
    ]:
        assert interface_difference(a, dataclasses.replace(a, **{field: value})) == field
