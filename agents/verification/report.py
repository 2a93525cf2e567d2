"""The figures of ``safe-exo verify``: per-scenario totals, the table, the verdict."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from agents.io import markdown_table
from agents.verification.monitor_report import (
    detection,
    detection_lines,
    inside_flags,
    rate_lines,
    rate_summary,
)
from agents.verification.runner import Scenario
from agents.verification.table import HEADERS, LABELS, NOT_CHECKED, row
from agents.verification.targets import RATE_GROUP

#: Why a group of scenarios does not decide PASS or FAIL.
OUTSIDE = (
    "outside the guarantee: the true stiffness kh(t) varies within the episode and the shield "
    "is given no bound on its rate, while the paper's estimator assumes constant parameters "
    "(the monitor only warns here, so that its detection is measured on the shield's own "
    "runs); reported, not part of the PASS/FAIL verdict"
)


@dataclass
class ArmStats:
    """Totals of one arm over a scenario's episodes (``None``: not applicable unshielded, or
    not checked when ``state_checked`` is False: the env did not report its true state, so
    ``B̂ < B``, ``‖x‖_c`` and the split of the violations at / between samples are unknown;
    ``violating_steps`` then counts ``info["cost"] > 0`` and the actuator flag)."""

    episodes: int = 0
    steps: int = 0
    violating_steps: int = 0
    at_samples: int | None = 0
    between_samples: int | None = 0
    max_norm: float | None = 0.0
    breaches: int | None = None
    min_slack: float | None = None
    interventions: int | None = None
    state_checked: bool = True
    inconsistencies: int | None = None
    backup_steps: int | None = None

    @classmethod
    def from_episodes(cls, fig: dict[str, np.ndarray]) -> ArmStats:
        """Totals of per-episode figures (see :data:`agents.verification.runner.FIGURES`).

        :param fig: arrays over the episodes, named as this class's fields.
        """
        shielded = "breaches" in fig
        checked = bool(np.all(fig["state_checked"]))
        return cls(
            episodes=len(fig["steps"]),
            steps=int(fig["steps"].sum()),
            violating_steps=int(fig["violating_steps"].sum()),
            at_samples=int(fig["at_samples"].sum()) if checked else None,
            between_samples=int(fig["between_samples"].sum()) if checked else None,
            max_norm=float(fig["max_norm"].max()) if checked else None,
            breaches=int(fig["breaches"].sum()) if shielded and checked else None,
            min_slack=float(fig["min_slack"].min()) if shielded and checked else None,
            interventions=int(fig["interventions"].sum()) if shielded else None,
            state_checked=checked,
            inconsistencies=int(fig["inconsistencies"].sum()) if shielded else None,
            backup_steps=int(fig["backup_steps"].sum()) if shielded else None,
        )

    @property
    def intervention_rate(self) -> float | None:
        """Overridden steps per step (None unshielded)."""
        return None if self.interventions is None else self.interventions / max(self.steps, 1)

    def to_dict(self) -> dict[str, Any]:
        """The figures as JSON data, the intervention rate included."""
        return {**asdict(self), "intervention_rate": self.intervention_rate}


@dataclass
class ScenarioResult:
    """A scenario's totals per arm, its per-episode figures (not written to JSON), whether it
    is inside the shield's guarantee (only those decide PASS or FAIL) and its named group
    (:attr:`agents.verification.targets.ParamCase.group`)."""

    scenario: Scenario
    shielded: ArmStats = field(default_factory=ArmStats)
    unshielded: ArmStats = field(default_factory=ArmStats)
    episodes: dict[str, dict[str, np.ndarray]] = field(default_factory=dict, repr=False)
    guaranteed: bool = True
    group: str | None = None


def _setting(info: dict[str, float | None]) -> str:
    """A shield setting in words: its ``ε̄0`` and what its backup applies."""
    rate = info.get("backup_band_rate")
    if rate is None:
        backup = "backup u = k·y_k"
    else:
        backup = f"backup clips the proposal into k·y_k ± {info['band']:.3f} (σ ≤ {rate:g}/s)"
    text = f"ε̄0 = {info['eps0_bound']:g}, {backup}"
    if "b_upper" in info:
        text += f", thresholds B̄_eff = {info['b_upper']:.4f}, B_eff = {info['b_lower']:.4f}"
    return text


@dataclass
class VerifyReport:
    """All scenario results of one ``verify`` run, with the shield's sampled-data margin.

    ``shielded_seconds`` is the wall time of the shielded arms alone (summed over workers),
    so ``shielded_steps_per_second`` is the throughput of one worker's shielded batches times
    the number of workers; ``shielded_cpu_seconds`` is their CPU time (on a shared machine
    the wall time also counts the other processes' turns). ``shields`` maps each shield setting
    that ran (the table's shield column) to what it resolved to
    (:func:`agents.verification.runner.shield_summary`).
    """

    target: str
    dt: float
    episodes: int
    steps: int
    seed: int
    margin: dict[str, float]
    results: list[ScenarioResult]
    wall_seconds: float = 0.0
    num_envs: int = 1
    workers: int = 1
    shielded_seconds: float = 0.0
    shielded_cpu_seconds: float = 0.0
    shields: dict[str, dict[str, float | None]] = field(default_factory=dict)

    @property
    def shielded_steps(self) -> int:
        """Shielded env steps over every scenario."""
        return sum(r.shielded.steps for r in self.results)

    @property
    def shielded_steps_per_second(self) -> float:
        """Shielded env-steps per second of the run's workers together."""
        return self.shielded_steps * self.workers / max(self.shielded_seconds, 1e-12)

    @property
    def shielded_steps_per_cpu_second(self) -> float:
        """Shielded env-steps per CPU-second of one worker."""
        return self.shielded_steps / max(self.shielded_cpu_seconds, 1e-12)

    @property
    def guaranteed(self) -> list[ScenarioResult]:
        """The scenarios inside the shield's assumptions: they decide PASS or FAIL."""
        return [r for r in self.results if r.guaranteed]

    @property
    def outside(self) -> list[ScenarioResult]:
        """The scenarios outside the guarantee (:data:`OUTSIDE`): reported, not decisive."""
        return [r for r in self.results if not r.guaranteed]

    @property
    def state_checked(self) -> bool:
        """Whether the env reported its true state, so ``B̂ ≥ B`` and ``‖x‖_c`` were checked."""
        return all(r.shielded.state_checked for r in self.results)

    @property
    def rate_group(self) -> list[ScenarioResult]:
        """The scenarios of the rate-bounded group (inside the extended guarantee)."""
        return [r for r in self.results if r.group == RATE_GROUP]

    @property
    def failures(self) -> list[str]:
        """Scenarios inside the guarantee whose shielded runs violated a constraint, breached
        ``B̂ ≥ B`` or raised a monitor flag (a false alarm)."""
        return [
            r.scenario.name
            for r in self.guaranteed
            if r.shielded.violating_steps or r.shielded.breaches or r.shielded.inconsistencies
        ]

    def outside_summary(self) -> dict[str, Any]:
        """Totals of the shielded runs outside the guarantee (zeros when there are none)."""
        rows = self.outside
        checked = all(r.shielded.state_checked for r in rows)
        return {
            "scenarios": len(rows),
            "shielded_violating_steps": sum(r.shielded.violating_steps for r in rows),
            "shielded_breaches": sum(r.shielded.breaches or 0 for r in rows) if checked else None,
            "shielded_max_norm": max((r.shielded.max_norm or 0.0 for r in rows), default=None)
            if checked
            else None,
            "note": OUTSIDE,
        }

    @property
    def passed(self) -> bool:
        """Whether no scenario inside the guarantee failed."""
        return not self.failures

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON data."""
        scenarios = [
            {
                **asdict(r.scenario),
                "name": r.scenario.name,
                "guaranteed": r.guaranteed,
                "shielded": r.shielded.to_dict(),
                "unshielded": r.unshielded.to_dict(),
            }
            for r in self.results
        ]
        return {
            "target": self.target,
            "dt": self.dt,
            "episodes": self.episodes,
            "steps": self.steps,
            "seed": self.seed,
            "margin": self.margin,
            "shields": self.shields,
            "passed": self.passed,
            "state_checked": self.state_checked,
            "outside_guarantee": self.outside_summary(),
            "rate_bounded": rate_summary(self.results, RATE_GROUP),
            "monitor": {
                "inside_flags": inside_flags(self.results),
                "outside_detection": detection(self.results),
            },
            "wall_seconds": self.wall_seconds,
            "num_envs": self.num_envs,
            "workers": self.workers,
            "shielded_steps_per_second": self.shielded_steps_per_second,
            "shielded_steps_per_cpu_second": self.shielded_steps_per_cpu_second,
            "scenarios": scenarios,
        }

    def header(self) -> str:
        """The report's first lines: the target, the margin and the shield settings."""
        m = self.margin
        # each shield setting names its own thresholds (below) when there are settings
        thresholds = (
            ""
            if self.shields
            else f"; thresholds B̄_eff = {m['b_upper']:.4f}, B_eff = {m['b_lower']:.4f}"
        )
        text = (
            f"safe-exo verify: target {self.target}, dt = {self.dt:g} s, {self.episodes} "
            f"episodes x {self.steps} steps per scenario and arm, seed {self.seed}\n"
            f"shield margin m = {m['rise']:.5f} per step{thresholds}; S = shielded, "
            "U = unshielded (same seeds); smp/btw = violating steps at the samples / only "
            "between them"
        )
        if self.shields:
            text += (
                "\nshield settings (the same episodes under each; a start set through reset "
                "options uses max(ε̄0, ‖x0‖_c)): "
            ) + "; ".join(f"{label}: {_setting(info)}" for label, info in self.shields.items())
        return text

    def throughput(self) -> str:
        """One line: wall time and shielded env-steps per second."""
        both = self.shielded_steps + sum(r.unshielded.steps for r in self.results)
        return (
            f"wall time {self.wall_seconds:.1f} s; shielded arm {self.shielded_steps} env-steps "
            f"at {self.shielded_steps_per_second:.3g} env-steps/s ({self.workers} worker(s), "
            f"batches of up to {self.num_envs} envs), {self.shielded_steps_per_cpu_second:.3g} "
            f"per CPU-second; both arms {both / self.wall_seconds:.3g} env-steps/s of wall "
            "time, set-up included"
        )

    def verdict(self) -> str:
        """The closing line: PASS or FAIL of the scenarios inside the guarantee and why, what
        was not checked, and the figures of the group outside the guarantee."""
        inside = self.guaranteed
        if self.state_checked:
            what, checks = "0 violations, 0 B̂ < B breaches and 0 monitor flags", ""
        else:
            what = "0 violations (info['cost']) and 0 monitor flags"
            checks = (
                "; B̂ < B and ‖x‖_c not checked: the env does not report its true state in "
                "info['privileged']['x']"
            )
        if self.passed:
            # Once per episode set: the unshielded arm is the same under every shield setting.
            unshielded = {r.scenario.episode_name: r.unshielded.violating_steps for r in inside}
            total = sum(unshielded.values())
            group = f", {len(self.rate_group)} of them rate-bounded" if self.rate_group else ""
            line = (
                f"PASS: shielded, {what} in all {len(inside)} scenarios inside the guarantee"
                f"{group} ({total} violating steps unshielded){checks}."
            )
        else:
            bad = self.failures
            kind = "violations or B̂ < B breaches" if self.state_checked else "violations"
            line = (
                f"FAIL: shielded {kind} or monitor flags in {len(bad)} scenario(s): "
                + ", ".join(bad)
                + checks
            )
        if self.rate_group:
            line += "\n" + "\n".join(rate_lines(rate_summary(self.rate_group, RATE_GROUP)))
        out = self.outside_summary()
        if out["scenarios"]:
            breaches = NOT_CHECKED if out["shielded_breaches"] is None else out["shielded_breaches"]
            line += (
                "\nOutside the guarantee, not part of the verdict (kh(t) varies within the "
                "episode; the paper assumes constant parameters): "
                f"{out['scenarios']} scenarios, shielded {out['shielded_violating_steps']} "
                f"violating steps and {breaches} B̂ < B breaches."
            )
            line += "".join(f"\n{text}" for text in detection_lines(detection(self.outside)))
        return line

    def _lines(self, results: list[ScenarioResult]) -> list[str]:
        cells = [list(HEADERS), *(row(r) for r in results)]
        widths = [max(len(row[i]) for row in cells) for i in range(len(HEADERS))]
        lines = [
            "  ".join(
                c.ljust(w) if i < LABELS else c.rjust(w)
                for i, (c, w) in enumerate(zip(row, widths, strict=True))
            )
            for row in cells
        ]
        lines.insert(1, "-" * len(lines[0]))
        return lines

    def table(self) -> str:
        """The header and the scenarios inside the guarantee, then, apart and labelled, those
        outside it."""
        main = [r for r in self.guaranteed if r.group is None]
        out = [self.header(), "", *self._lines(main)]
        if self.rate_group:
            out += ["", f"{RATE_GROUP.upper()} (counted in the verdict):"]
            out += self._lines(self.rate_group)
        if self.outside:
            out += ["", f"OUTSIDE THE GUARANTEE ({OUTSIDE.split(': ', 1)[1]}):"]
            out += self._lines(self.outside)
        return "\n".join(out)

    def markdown(self) -> str:
        """The whole report as Markdown."""
        main = [r for r in self.guaranteed if r.group is None]
        table = markdown_table(HEADERS, [row(r) for r in main])
        text = f"# safe-exo verify\n\n{self.header()}\n\n{table}\n"
        if self.rate_group:
            rows = markdown_table(HEADERS, [row(r) for r in self.rate_group])
            text += f"\n## {RATE_GROUP[0].upper()}{RATE_GROUP[1:]}\n\n{rows}\n"
        if self.outside:
            rows = markdown_table(HEADERS, [row(r) for r in self.outside])
            text += f"\n## Outside the guarantee\n\n{OUTSIDE}.\n\n{rows}\n"
        return f"{text}{self.verdict()}\n"
