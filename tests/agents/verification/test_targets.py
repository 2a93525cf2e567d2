"""Targets pass a shield setting's keywords to the shield they build."""

from __future__ import annotations

import pytest

from agents.examples.third_order import CERTIFICATE_FILE, PLANT_FILE, ThirdOrderEnv
from agents.verification.targets import (
    PAPER_SHIELD,
    TARGETS,
    sync_vector_env,
    third_order_vector_shield,
)
from agents.verification.user import user_target

SETTINGS = {"b_upper": -0.05, "b_lower": -0.07, "intervention_penalty": 0.5}


def _check(shield) -> None:
    assert shield.settings.b_upper == -0.05 and shield.settings.b_lower == -0.07
    assert shield.settings.intervention_penalty == 0.5


def test_the_third_order_vector_shield_takes_a_settings_keywords() -> None:
    venv = sync_vector_env(ThirdOrderEnv, 2)
    try:
        _check(third_order_vector_shield(venv, **SETTINGS))
        assert third_order_vector_shield(venv).settings.b_upper == -0.01  # the default
    finally:
        venv.close()


@pytest.mark.parametrize("kind", ["built-in", "own env"])
def test_a_targets_shield_factory_takes_a_settings_keywords(kind: str) -> None:
    if kind == "built-in":
        target = TARGETS["third-order"]()
    else:
        env = "agents.examples.third_order:ThirdOrderEnv"
        target = user_target(
            PLANT_FILE, env, u_max=1.0, output_index=0, certificate=CERTIFICATE_FILE
        )
    assert target.shields == (PAPER_SHIELD,)  # no band unless a target declares one
    venv = target.make_vec_env(target.references[0], None, 10, 2)
    try:
        _check(target.make_shield(venv, **SETTINGS))
    finally:
        venv.close()
