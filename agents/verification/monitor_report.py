"""What ``safe-exo verify`` reports of the shield's consistency monitor and of its drift bound.

- **Inside the guarantee** (the rate-bounded group included) the monitor must raise no flag: a
  flag there is a false alarm, which would force the backup for nothing, and fails the run.
- **The rate-bounded group** (:data:`agents.verification.targets.RATE_GROUP`): per rate, the
  shielded runs' violations, ``B̂ + R < B`` breaches and the fraction of steps in backup (what
  certifying the drift costs).
- **Outside the guarantee**, per shield setting: of the episodes that break ``B̂ ≥ B`` or
  violate a constraint (``failing``), how many the monitor flagged at all, how many before
  the first failure, and by how many steps (median and least) it flagged first. Those runs
  use ``on_inconsistency="warn"``, so they are the shield's runs without the monitor's hold.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def inside_flags(results: Sequence[Any]) -> int:
    """Failed consistency checks, shielded, over the scenarios inside the guarantee.

    :param results: :class:`agents.verification.report.ScenarioResult` of the run.
    """
    return sum(r.shielded.inconsistencies or 0 for r in results if r.guaranteed)


def rate_summary(results: Sequence[Any], group: str) -> dict[str, dict[str, Any]]:
    """Per plant case of ``group`` (one per rate): scenarios, shielded steps, violating steps,
    breaches, monitor flags, the fraction of steps in backup, and its largest value in one
    scenario (policy, reference, start and shield setting).

    :param results: the scenario results.
    :param group: the group's name.
    """
    out: dict[str, dict[str, Any]] = {}
    for r in results:
        if r.group != group:
            continue
        row = out.setdefault(
            r.scenario.params,
            {"scenarios": 0, "steps": 0, "violating_steps": 0, "breaches": 0, "flags": 0,
             "backup_steps": 0, "largest_backup_fraction": 0.0},
        )  # fmt: skip
        s = r.shielded
        row["scenarios"] += 1
        row["steps"] += s.steps
        row["violating_steps"] += s.violating_steps
        row["breaches"] += s.breaches or 0
        row["flags"] += s.inconsistencies or 0
        row["backup_steps"] += s.backup_steps or 0
        fraction = (s.backup_steps or 0) / max(s.steps, 1)
        row["largest_backup_fraction"] = max(row["largest_backup_fraction"], fraction)
    for row in out.values():
        row["backup_fraction"] = row["backup_steps"] / max(row["steps"], 1)
    return out


def _lead(flag: np.ndarray, event: np.ndarray) -> dict[str, Any]:
    """Of the episodes with an ``event`` (step >= 0): how many flagged, how many no later than
    the event, and by how many steps (median, least) the flag came first."""
    happened = event >= 0
    first = happened & (flag >= 0) & (flag <= event)
    lead = (event - flag)[first]
    return {
        "episodes": int(happened.sum()),
        "flagged": int((happened & (flag >= 0)).sum()),
        "flagged_first": int(first.sum()),
        "lead_median": float(np.median(lead)) if lead.size else None,
        "lead_min": int(lead.min()) if lead.size else None,
    }


def detection(results: Sequence[Any]) -> dict[str, dict[str, Any]]:
    """The monitor's detection on the scenarios outside the guarantee, per shield setting.

    :param results: the scenario results (those outside the guarantee are read).
    :return: per setting: ``episodes``, ``flagged_episodes`` (flagged at some step), and for
        the episodes that break ``B̂ ≥ B`` or violate (``failing``) and for those that violate
        a constraint (``violating``): their count (``episodes``), how many the monitor flagged
        (``flagged``), how many no later than the first such step (``flagged_first``) and by
        how many steps (``lead_median``, ``lead_min``; None without one).
    """
    by: dict[str, list[tuple[np.ndarray, ...]]] = {}
    for r in results:
        if r.guaranteed or "first_flag" not in r.episodes.get("shielded", {}):
            continue
        e = r.episodes["shielded"]
        by.setdefault(r.scenario.shield, []).append(
            (e["first_flag"], e["first_failure"], e["first_violation"])
        )
    out = {}
    for shield, parts in by.items():
        flag, fail, violation = (np.concatenate(col) for col in zip(*parts, strict=True))
        out[shield] = {
            "episodes": int(flag.size),
            "flagged_episodes": int((flag >= 0).sum()),
            "failing": _lead(flag, fail),
            "violating": _lead(flag, violation),
        }
    return out


def _words(d: dict[str, Any], what: str) -> str:
    lead = (
        f", by {d['lead_median']:g} steps (median; least {d['lead_min']})"
        if d["lead_median"] is not None
        else ""
    )
    return (
        f"{d['episodes']} {what}: flagged {d['flagged']}, {d['flagged_first']} no later than "
        f"the first such step{lead}"
    )


def detection_lines(found: dict[str, dict[str, Any]]) -> list[str]:
    """:func:`detection` in words, one line per shield setting.

    :param found: its result.
    """
    return [
        f"monitor under {shield} ({d['episodes']} episodes, {d['flagged_episodes']} flagged): "
        + _words(d["failing"], "break B̂ ≥ B or violate")
        + "; "
        + _words(d["violating"], "violate")
        for shield, d in found.items()
    ]


def rate_lines(summary: dict[str, dict[str, Any]]) -> list[str]:
    """:func:`rate_summary` in words, one line per rate.

    :param summary: its result.
    """
    return [
        f"{label}: {row['scenarios']} scenarios, shielded {row['violating_steps']} violating "
        f"steps, {row['breaches']} B̂ + R < B breaches, {row['flags']} monitor flags, "
        f"{100 * row['backup_fraction']:.1f}% of steps in backup (up to "
        f"{100 * row['largest_backup_fraction']:.1f}% in one scenario)"
        for label, row in summary.items()
    ]
