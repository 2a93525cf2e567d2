"""The verify report names each row's shield setting in the table, the markdown and the JSON."""

from __future__ import annotations

import json

import pytest

from agents.verification.report import ArmStats, ScenarioResult, VerifyReport
from agents.verification.runner import Scenario

BAND = "band r=-0.2, B̄=0"
SHIELDS = {
    "paper backup": {"eps0_bound": 0.0, "backup_band_rate": None, "band": 0.0},
    BAND: {"eps0_bound": 0.0, "backup_band_rate": -0.2, "band": 1.123828125},
}
MARGIN = {"rise": 0.005, "b_upper": -0.01, "b_lower": -0.02, "backup_rate": -0.45}


def _result(shield: str, interventions: int) -> ScenarioResult:
    shielded = ArmStats(1, 10, 0, 0, 0, 0.99, 0, 0.0, interventions)
    unshielded = ArmStats(1, 10, 3, 3, 0, 1.2)
    sc = Scenario("adversary", "multisine", "kh=12", "inside", shield)
    return ScenarioResult(sc, shielded, unshielded)


@pytest.fixture
def report() -> VerifyReport:
    results = [_result("paper backup", 2), _result(BAND, 4)]
    return VerifyReport("exo", 0.02, 1, 10, 0, MARGIN, results, shields=SHIELDS)


def test_the_table_has_a_shield_column_naming_each_rows_setting(report: VerifyReport) -> None:
    lines = report.table().splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("policy"))
    columns = lines[head].split()
    assert columns[:5] == ["policy", "reference", "plant", "start", "shield"]
    paper, band = lines[head + 2], lines[head + 3]
    assert "  paper backup  " in paper and BAND not in paper
    assert f"  {BAND}  " in band and "paper backup" not in band
    assert band.split()[-6] == "40.0%"  # the band row's own interventions (4 of 10 steps)


def test_the_header_says_what_each_setting_applies_in_backup_mode(report: VerifyReport) -> None:
    header = report.header().splitlines()[-1]
    assert header.startswith("shield settings (the same episodes under each")
    assert "paper backup: ε̄0 = 0, backup u = k·y_k" in header
    assert f"{BAND}: ε̄0 = 0, backup clips the proposal into k·y_k ± 1.124 (σ ≤ -0.2/s)" in header


def test_markdown_and_json_name_each_rows_setting(report: VerifyReport) -> None:
    markdown = report.markdown()
    assert "| policy | reference | plant | start | shield | S viol |" in markdown
    assert "| adversary | multisine | kh=12 | inside | band r=-0.2, B̄=0 | 0 |" in markdown
    data = json.loads(json.dumps(report.to_dict()))
    assert data["shields"] == SHIELDS
    rows = data["scenarios"]
    assert [r["shield"] for r in rows] == ["paper backup", BAND]
    assert [r["name"] for r in rows] == [
        "adversary/multisine/kh=12/inside",
        "adversary/multisine/kh=12/inside/band r=-0.2, B̄=0",
    ]
    assert [r["shielded"]["interventions"] for r in rows] == [2, 4]


def test_the_unshielded_total_counts_each_episode_once(report: VerifyReport) -> None:
    # Both settings run the same episodes, whose unshielded arm does not see the shield.
    assert report.passed
    assert "in all 2 scenarios inside the guarantee (3 violating steps unshielded)" in (
        report.verdict()
    )
