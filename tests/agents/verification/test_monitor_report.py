"""The monitor's detection figures of ``safe-exo verify``, against hand-counted episodes."""

from __future__ import annotations

import numpy as np

from agents.verification.monitor_report import detection, detection_lines, inside_flags
from agents.verification.report import ArmStats, ScenarioResult
from agents.verification.runner import Scenario


def _result(shield: str, flag, fail, violation, guaranteed: bool = False) -> ScenarioResult:
    e = {
        "first_flag": np.array(flag),
        "first_failure": np.array(fail),
        "first_violation": np.array(violation),
    }
    stats = ArmStats(
        len(flag), 10, 0, 0, 0, 1.0, 0, 0.0, 0, True, int((e["first_flag"] >= 0).sum())
    )
    sc = Scenario("random", "multisine", "kh(t) piecewise", "rest", shield)
    return ScenarioResult(sc, stats, episodes={"shielded": e}, guaranteed=guaranteed)


def test_detection_counts_flags_before_the_first_failure_and_the_lead() -> None:
    rows = [
        # flagged at 3 before a failure at 5 (lead 2) and a violation at 8 (lead 5); flagged at
        # 10 after a failure at 2; never flagged, failing at 7; flagged at the reset, no failure
        _result("a", [3, 10, -1, 0], [5, 2, 7, -1], [8, -1, -1, -1]),
        _result("b", [4], [4], [6]),  # flagged on the failing step itself: lead 0
        _result("a", [9], [1], [1], guaranteed=True),  # inside the guarantee: not counted
    ]
    found = detection(rows)
    assert found["a"] == {
        "episodes": 4,
        "flagged_episodes": 3,
        "failing": {
            "episodes": 3,
            "flagged": 2,
            "flagged_first": 1,
            "lead_median": 2.0,
            "lead_min": 2,
        },
        "violating": {
            "episodes": 1,
            "flagged": 1,
            "flagged_first": 1,
            "lead_median": 5.0,
            "lead_min": 5,
        },
    }
    assert found["b"]["failing"]["lead_min"] == 0 and found["b"]["violating"]["lead_min"] == 2
    lines = detection_lines(found)
    assert lines[0].startswith("monitor under a (4 episodes, 3 flagged): 3 break B̂ ≥ B")
    assert inside_flags(rows) == 1


def test_no_failing_episode_gives_no_lead() -> None:
    found = detection([_result("a", [-1, 2], [-1, -1], [-1, -1])])
    assert found["a"]["failing"] == {
        "episodes": 0,
        "flagged": 0,
        "flagged_first": 0,
        "lead_median": None,
        "lead_min": None,
    }
    assert "by" not in detection_lines(found)[0]
