"""Scenarios of ``safe-exo verify`` under each shield setting: the grid, the names, the seeds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from agents.errors import AgentInputError
from agents.verification.runner import (
    Scenario,
    check_scenarios,
    default_scenarios,
    plan_episode,
    run_batch,
    scenario_key,
    select_scenarios,
)
from agents.verification.targets import (
    ARM_THRESHOLDS,
    BACKUP_BAND_RATE,
    PAPER_BACKUP,
    PAPER_SHIELD,
    TARGETS,
)
from shields import Certificate

EXO = TARGETS["exo"]()
EXO_CERT = Certificate.load("safe_exo_env/data/exo_certificate.json")
BAND = f"band r={BACKUP_BAND_RATE:g}, B̄=0"  # the shielded arm's, from the packaged YAML
GRID = default_scenarios(EXO)
BAND_ROWS = [s for s in GRID if s.shield == BAND]


def test_the_exo_target_verifies_the_paper_backup_and_the_band_at_the_named_rate() -> None:
    assert EXO.shields[0] == PAPER_SHIELD and PAPER_SHIELD.settings == {}
    assert [c.label for c in EXO.shields] == [PAPER_BACKUP, BAND]
    assert EXO.shields[1].settings == {"backup_band_rate": BACKUP_BAND_RATE, **ARM_THRESHOLDS}


def test_every_scenario_inside_the_guarantee_also_runs_under_the_band() -> None:
    """Every row runs under the band too, in the paper backup's order: the plants inside the
    guarantee, the rate-bounded ones and those outside it (where the monitor's detection is
    measured under both settings)."""
    paper = [s for s in GRID if s.shield == PAPER_BACKUP]
    assert len(paper) == 90 and len(BAND_ROWS) == 90 and len(paper) + len(BAND_ROWS) == len(GRID)
    assert [s.episode_name for s in BAND_ROWS] == [s.episode_name for s in paper]
    assert {s.params for s in BAND_ROWS} == {c.label for c in EXO.parameters}
    assert {s.policy for s in BAND_ROWS} == set(EXO.policies)
    assert {s.start for s in BAND_ROWS} == {"rest", "inside"}
    assert {s.reference for s in BAND_ROWS} == {"paper", "multisine"}
    assert len({s.name for s in GRID}) == len(GRID)


def test_a_target_with_one_shield_setting_keeps_its_grid() -> None:
    grid = default_scenarios(TARGETS["third-order"]())
    assert {s.shield for s in grid} == {PAPER_BACKUP}
    assert all(s.name == s.episode_name for s in grid)


def test_the_paper_backup_keeps_the_four_part_name_the_band_appends_its_label() -> None:
    sc = Scenario("adversary", "multisine", "kh=12", "inside")
    assert sc.shield == PAPER_BACKUP and sc.name == "adversary/multisine/kh=12/inside"
    twin = dataclasses.replace(sc, shield=BAND)
    assert twin.name == f"adversary/multisine/kh=12/inside/{BAND}"
    assert twin.episode_name == sc.episode_name and scenario_key(twin) == scenario_key(sc)
    # benchmarks/bench_verify.py's exact pattern still selects one row; '*/band*' the band's.
    assert select_scenarios(GRID, sc.name) == [sc]
    assert select_scenarios(GRID, "*/band*") == BAND_ROWS


def test_an_unknown_shield_setting_is_refused_naming_it() -> None:
    bad = Scenario("random", "multisine", "kh=4", "rest", "band r=-0.5")
    match = rf"shield setting in \['paper backup', '{BAND}'\], got shield 'band r=-0.5'"
    with pytest.raises(AgentInputError, match=match):
        check_scenarios(EXO, [bad])


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(BAND_ROWS),
    st.integers(0, 2**32 - 1),
    st.integers(0, 10**6),
)
def test_every_shield_setting_plans_the_same_episodes(band: Scenario, seed: int, e: int) -> None:
    paper = dataclasses.replace(band, shield=PAPER_BACKUP)
    a = plan_episode(EXO, paper, 0, e, seed, EXO_CERT)
    b = plan_episode(EXO, band, 7, e, seed, EXO_CERT)
    assert a.env_seed == b.env_seed
    assert a.options.keys() == b.options.keys()
    for key in a.options:
        np.testing.assert_array_equal(a.options[key], b.options[key])
    np.testing.assert_array_equal(a.policy_seed.generate_state(4), b.policy_seed.generate_state(4))


def test_a_batch_of_two_shield_settings_is_refused() -> None:
    venv = EXO.make_vec_env("multisine", None, 5, 2)
    try:
        shield = EXO.make_shield(venv)
        sc = Scenario("random", "multisine", "kh=4", "rest")
        mixed = [sc, dataclasses.replace(sc, shield=BAND)]
        with pytest.raises(AgentInputError, match="a batch runs one shield setting, got"):
            run_batch(EXO, venv, shield, mixed, [(0, 0), (1, 0)], steps=5, seed=0)
    finally:
        venv.close()
