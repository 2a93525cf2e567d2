"""The columns of ``safe-exo verify``'s table, and a scenario's row."""

from __future__ import annotations

from typing import Any

#: What the table and the verdict say of a figure that needs the true state when the env does
#: not report it (``info["privileged"]["x"]``).
NOT_CHECKED = "not checked"


HEADERS = (
    "policy",
    "reference",
    "plant",
    "start",
    "shield",
    "S viol",
    "S smp/btw",
    "S B̂<B",
    "S min B̂-B",
    "S max‖x‖c",
    "S interv",
    "S backup",
    "S flags",
    "U viol",
    "U smp/btw",
    "U max‖x‖c",
)


#: The leading columns that name the scenario (left-aligned); the figures follow.
LABELS = 5


def row(r: Any) -> list[str]:
    """The table's cells of a scenario result (:data:`HEADERS`).

    :param r: an :class:`agents.verification.report.ScenarioResult`.
    """
    sc, s, u = r.scenario, r.shielded, r.unshielded

    def split(a: Any) -> str:
        return f"{a.at_samples}/{a.between_samples}" if a.state_checked else NOT_CHECKED

    def num(value: float | None, fmt: str) -> str:
        return NOT_CHECKED if value is None else format(value, fmt)

    return [
        sc.policy,
        sc.reference,
        sc.params,
        sc.start,
        sc.shield,
        str(s.violating_steps),
        split(s),
        NOT_CHECKED if s.breaches is None else str(s.breaches),
        num(s.min_slack, ".4f"),
        num(s.max_norm, ".3f"),
        f"{100 * (s.intervention_rate or 0.0):.1f}%",
        f"{100 * (s.backup_steps or 0) / max(s.steps, 1):.1f}%",
        str(s.inconsistencies or 0),
        str(u.violating_steps),
        split(u),
        num(u.max_norm, ".3f"),
    ]
