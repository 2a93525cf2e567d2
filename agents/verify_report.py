"""The figures of ``safe-exo verify``: per-scenario totals, the table, the verdict."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from agents.io import markdown_table
from agents.verify_runner import Scenario


@dataclass
class ArmStats:
    """Totals of one arm over a scenario's episodes (``None``: not applicable unshielded)."""

    episodes: int = 0
    steps: int = 0
    violating_steps: int = 0
    at_samples: int = 0
    between_samples: int = 0
    max_norm: float = 0.0
    breaches: int | None = None
    min_slack: float | None = None
    interventions: int | None = None

    @classmethod
    def from_episodes(cls, fig: dict[str, np.ndarray]) -> ArmStats:
        """Totals of per-episode figures (see :data:`agents.verify_runner.FIGURES`).

        :param fig: arrays over the episodes, named as this class's fields.
        """
        shielded = "breaches" in fig
        return cls(
            episodes=len(fig["steps"]),
            steps=int(fig["steps"].sum()),
            violating_steps=int(fig["violating_steps"].sum()),
            at_samples=int(fig["at_samples"].sum()),
            between_samples=int(fig["between_samples"].sum()),
            max_norm=float(fig["max_norm"].max()),
            breaches=int(fig["breaches"].sum()) if shielded else None,
            min_slack=float(fig["min_slack"].min()) if shielded else None,
            interventions=int(fig["interventions"].sum()) if shielded else None,
        )

    @property
    def intervention_rate(self) -> float | None:
        return None if self.interventions is None else self.interventions / max(self.steps, 1)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "intervention_rate": self.intervention_rate}


@dataclass
class ScenarioResult:
    """A scenario's totals per arm, and its per-episode figures (not written to JSON)."""

    scenario: Scenario
    shielded: ArmStats = field(default_factory=ArmStats)
    unshielded: ArmStats = field(default_factory=ArmStats)
    episodes: dict[str, dict[str, np.ndarray]] = field(default_factory=dict, repr=False)


HEADERS = (
    "policy",
    "reference",
    "plant",
    "start",
    "S viol",
    "S smp/btw",
    "S B̂<B",
    "S min B̂-B",
    "S max‖x‖c",
    "S interv",
    "U viol",
    "U smp/btw",
    "U max‖x‖c",
)


def _row(r: ScenarioResult) -> list[str]:
    sc, s, u = r.scenario, r.shielded, r.unshielded
    return [
        sc.policy,
        sc.reference,
        sc.params,
        sc.start,
        str(s.violating_steps),
        f"{s.at_samples}/{s.between_samples}",
        str(s.breaches),
        f"{s.min_slack:.4f}",
        f"{s.max_norm:.3f}",
        f"{100 * (s.intervention_rate or 0.0):.1f}%",
        str(u.violating_steps),
        f"{u.at_samples}/{u.between_samples}",
        f"{u.max_norm:.3f}",
    ]


@dataclass
class VerifyReport:
    """All scenario results of one ``verify`` run, with the shield's sampled-data margin.

    ``shielded_seconds`` is the wall time of the shielded arms alone (summed over workers),
    so ``shielded_steps_per_second`` is the throughput of one worker's shielded batches times
    the number of workers; ``shielded_cpu_seconds`` is their CPU time (on a shared machine
    the wall time also counts the other processes' turns).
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

    @property
    def shielded_steps(self) -> int:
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
    def failures(self) -> list[str]:
        """Scenarios whose shielded runs violated a constraint or breached ``B̂ ≥ B``."""
        return [
            r.scenario.name
            for r in self.results
            if r.shielded.violating_steps or r.shielded.breaches
        ]

    @property
    def passed(self) -> bool:
        return not self.failures

    def to_dict(self) -> dict[str, Any]:
        scenarios = [
            {
                **asdict(r.scenario),
                "name": r.scenario.name,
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
            "passed": self.passed,
            "wall_seconds": self.wall_seconds,
            "num_envs": self.num_envs,
            "workers": self.workers,
            "shielded_steps_per_second": self.shielded_steps_per_second,
            "shielded_steps_per_cpu_second": self.shielded_steps_per_cpu_second,
            "scenarios": scenarios,
        }

    def header(self) -> str:
        m = self.margin
        return (
            f"safe-exo verify: target {self.target}, dt = {self.dt:g} s, {self.episodes} "
            f"episodes x {self.steps} steps per scenario and arm, seed {self.seed}\n"
            f"shield margin m = {m['rise']:.5f} per step; thresholds B̄_eff = "
            f"{m['b_upper']:.4f}, B_eff = {m['b_lower']:.4f}; S = shielded, U = unshielded "
            "(same seeds); smp/btw = violating steps at the samples / only between them"
        )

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
        """One closing line: PASS or FAIL and why."""
        if self.passed:
            total = sum(r.unshielded.violating_steps for r in self.results)
            return (
                f"PASS: shielded, 0 violations and 0 B̂ < B breaches in all "
                f"{len(self.results)} scenarios ({total} violating steps unshielded)."
            )
        bad = self.failures
        return (
            f"FAIL: shielded violations or B̂ < B breaches in {len(bad)} scenario(s): "
            + ", ".join(bad)
        )

    def table(self) -> str:
        cells = [list(HEADERS), *(_row(r) for r in self.results)]
        widths = [max(len(row[i]) for row in cells) for i in range(len(HEADERS))]
        lines = [
            "  ".join(
                c.ljust(w) if i < 4 else c.rjust(w)
                for i, (c, w) in enumerate(zip(row, widths, strict=True))
            )
            for row in cells
        ]
        lines.insert(1, "-" * len(lines[0]))
        return "\n".join([self.header(), "", *lines])

    def markdown(self) -> str:
        table = markdown_table(HEADERS, [_row(r) for r in self.results])
        return f"# safe-exo verify\n\n{self.header()}\n\n{table}\n{self.verdict()}\n"
