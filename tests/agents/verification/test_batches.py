"""``run_verify`` under each shield setting: the band is sound, and it is the band that runs."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from agents.verification.batches import run_verify
from agents.verification.report import VerifyReport
from agents.verification.runner import Scenario
from agents.verification.targets import BACKUP_BAND_RATE, PAPER_BACKUP, TARGETS
from safe_exo_env.exo import PAPER_U_MAX
from shields import VectorBarrierShield

BAND = f"band r={BACKUP_BAND_RATE:g}, B̄=0"  # the shielded arm's, from the packaged YAML
EXO = TARGETS["exo"]()


@pytest.fixture(scope="module")
def report() -> VerifyReport:
    """The default grid, reduced: both shield settings on the same episodes."""
    return run_verify("exo", episodes=2, steps=300, seed=1)


def _twins(report: VerifyReport) -> list[tuple[Any, Any]]:
    """``(paper backup row, band row)`` for every band row."""
    paper = {
        r.scenario.episode_name: r for r in report.results if r.scenario.shield == PAPER_BACKUP
    }
    band = [r for r in report.results if r.scenario.shield == BAND and r.group is None]
    return [(paper[r.scenario.episode_name], r) for r in band if r.guaranteed]


def test_every_group_runs_under_both_settings(report: VerifyReport) -> None:
    """The rate-bounded group and the group outside the guarantee run under the band too,
    on the same episodes as under the paper's backup."""
    for keep in (lambda r: r.group is not None, lambda r: not r.guaranteed):
        rows = [r for r in report.results if keep(r)]
        by = {s: {r.scenario.episode_name for r in rows if r.scenario.shield == s} for s in (
            PAPER_BACKUP, BAND)}  # fmt: skip
        assert by[PAPER_BACKUP] == by[BAND] and len(by[BAND]) in (20, 40)


def test_the_band_scenarios_are_in_the_guaranteed_group_and_sound(report: VerifyReport) -> None:
    twins = _twins(report)
    assert len(twins) == 30 and report.passed
    for _, r in twins:
        s = r.shielded
        assert r.guaranteed and r.scenario in [g.scenario for g in report.guaranteed]
        assert (s.violating_steps, s.at_samples, s.between_samples, s.breaches) == (0, 0, 0, 0)
        assert s.steps == 600 and s.max_norm <= 1.0 and s.min_slack >= -1e-9


def test_both_settings_run_the_same_episodes(report: VerifyReport) -> None:
    for paper, band in _twins(report):
        # The unshielded arm does not see the shield: identical episodes give identical figures.
        for key, value in paper.episodes["unshielded"].items():
            np.testing.assert_array_equal(band.episodes["unshielded"][key], value)
    dangerous = [b for _, b in _twins(report) if b.unshielded.violating_steps > 0]
    assert len(dangerous) >= 12  # the band is tested where the unshielded plant fails


def test_the_band_changes_what_the_shield_does_on_the_same_seeds(report: VerifyReport) -> None:
    twins = _twins(report)
    changed = [(p, b) for p, b in twins if p.shielded.interventions != b.shielded.interventions]
    # Every policy that meets the backup (all but the random one, which rarely does).
    assert {b.scenario.policy for _, b in changed} >= {"tracker", "bang-bang", "adversary"}
    rise = report.margin["rise"]
    assert report.shields == {
        PAPER_BACKUP: {
            "eps0_bound": 0.0,
            "backup_band_rate": None,
            "band": 0.0,
            "b_upper": -0.01,
            "b_lower": -0.02,
        },
        BAND: {
            "eps0_bound": 0.0,
            "backup_band_rate": BACKUP_BAND_RATE,
            "band": report.shields[BAND]["band"],
            "b_upper": -rise,  # b_upper = 0 asks for the highest sound threshold, -m
            "b_lower": -rise - 0.01,
        },
    }
    # a band that changes actions (at r = -0.1 it is wider than u_max itself: the held backup
    # then hardly narrows a valid proposal, and σ <= r still holds, tests/shields/test_margin)
    assert report.shields[BAND]["band"] > 0.5 and np.isfinite(report.shields[BAND]["band"])


class RecordingShield(VectorBarrierShield):
    """The exo shield, logging each step's ``y_k``, mode and actions (and changing nothing)."""

    built: ClassVar[list[RecordingShield]] = []

    def __init__(self, env: Any, **settings: Any) -> None:
        super().__init__(env, **settings)
        self.trace: list[tuple[np.ndarray, ...]] = []
        RecordingShield.built.append(self)

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        y = self.core.y.copy()  # the sample the backup acts on: u = k·y_k
        out = super().step(actions)
        s = out[4]["shield"]
        proposed, applied = s["proposed_action"], s["applied_action"]
        self.trace.append((y, np.array(s["active"]), np.array(proposed), np.array(applied)))
        return out

    def backup_steps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(clip(k·y_k), proposed force, applied force)`` on the steps in backup mode."""
        y, active, proposed, applied = (np.concatenate(a) for a in zip(*self.trace, strict=True))
        to_u = self.core.action_map.to_u
        backup = np.clip(self.certificate.k * y, -PAPER_U_MAX, PAPER_U_MAX)
        return backup[active], to_u(proposed[active]), to_u(applied[active])


def test_in_backup_mode_the_band_applies_the_proposal_clipped_around_k_y() -> None:
    target = dataclasses.replace(EXO, make_shield=RecordingShield)
    rows = [
        Scenario("adversary", "multisine", "kh=12", "inside"),
        Scenario("tracker", "paper", "kh~U(4,12)", "rest"),
    ]
    tol = 1e-6  # the backup is sent as a float32 action
    for label in (PAPER_BACKUP, BAND):
        RecordingShield.built.clear()
        mine = [dataclasses.replace(s, shield=label) for s in rows]
        run_verify(target, episodes=4, steps=400, seed=3, scenarios=mine)
        ran = [shield for shield in RecordingShield.built if shield.trace]  # not the probe
        assert len(ran) == 2  # one per reference
        for shield in ran:
            backup, proposed, force = shield.backup_steps()
            band = shield.core.margin.band
            assert len(force) > 20
            if label == PAPER_BACKUP:
                assert band == 0.0
                np.testing.assert_allclose(force, backup, atol=tol)
                continue
            assert band > 0.5
            # The proposal clipped into [k·y_k − δ̄, k·y_k + δ̄] and the actuator limit ...
            within = np.clip(proposed, backup - band, backup + band)
            np.testing.assert_allclose(force, np.clip(within, -PAPER_U_MAX, PAPER_U_MAX), atol=tol)
            # ... which these policies, pushing outwards, leave mostly far from k·y_k.
            assert np.mean(np.abs(force - backup) > 0.5 * band) > 0.5


@settings(max_examples=5, deadline=None)
@given(
    st.sampled_from(EXO.policies),
    st.sampled_from(["kh=4", "kh=12", "kh~U(4,12)"]),
    st.sampled_from(EXO.starts),
    st.integers(0, 2**31 - 1),
)
def test_the_band_keeps_the_guarantee_on_any_seed(
    policy: str, plant: str, start: str, seed: int
) -> None:
    reference = "paper" if policy == "tracker" else "multisine"
    scenario = Scenario(policy, reference, plant, start, BAND)
    result = run_verify("exo", episodes=3, steps=250, seed=seed, scenarios=[scenario]).results[0]
    s = result.shielded
    assert (s.violating_steps, s.breaches) == (0, 0)
    assert s.max_norm <= 1.0 and s.min_slack >= -1e-9


@pytest.mark.parametrize("workers", [1, 2])
def test_progress_lines_count_the_episodes_of_every_worker(
    workers: int, capsys: pytest.CaptureFixture[str]
) -> None:
    report = run_verify(
        "third-order",  # a name: a factory that workers build again
        episodes=3,
        steps=20,
        num_envs=2,
        workers=workers,
        select="random/*",
        progress=True,
    )
    total = sum(r.shielded.steps for r in report.results) // 20
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("[verify]")]
    finished = [line for line in lines if " finished its " in line]
    assert len(finished) == workers
    assert f"{total}/{total} episodes (100%)" in finished[-1] and "ETA" in finished[-1]
    assert lines[-1].startswith(f"[verify] done: {total}/{total} episodes in ")
