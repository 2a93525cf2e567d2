"""``safe-exo verify``: a Monte Carlo and adversarial check of the shield's guarantee.

Every scenario (a row of the table) is run shielded and unshielded with identical seeds: the
same true parameters, initial state, reference and policy random stream. A scenario combines

* the true plant: at a vertex of the uncertainty polytope or drawn inside it;
* the start: at rest, or ``x0 = r·d/‖d‖_c`` with a random direction ``d`` and ``r ~ U(0, 1)``,
  i.e. inside the certified start set Ω_c (``ε̄0 = 1``), set through ``reset(options=...)``;
* the reference (the env's default, or the paper's ``1.2 sin(0.05·2π t)``);
* a policy that sees only the observation: ``random`` (uniform), ``bang-bang`` (±1 with random
  switching), ``tracker`` (a saturated PI tracker of the reference, unsafe because the
  reference asks for more than the limit) or ``adversary`` (``sign(y)``: push ``|y|`` outward).

Reported per arm: violating steps (``info["cost"] > 0``), split into those where the true state
at the sample (or the requested input) breaks a constraint and those where only the env's
between-sample check caught it; breaches of ``B̂ ≥ B = ‖x‖_c − 1`` (shielded only); the
smallest slack ``B̂ − B``; the largest true ``‖x‖_c``; and the intervention rate. Evaluation
reads ``info["privileged"]``; the shield never does. A target is an env factory, a shield
factory and samplers of the true parameters, so other plants plug in (see :data:`TARGETS`).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.io import markdown_table
from agents.targets import (
    TARGETS,
    Target,
)
from shields import BarrierShield, Certificate
from shields.errors import SampledDataError, ShieldConfigError
from shields.fileio import atomic_write_text, write_json

POLICIES = ("tracker", "random", "bang-bang", "adversary")
STARTS = ("rest", "inside")
#: ``B̂ < B − BREACH_TOL`` counts as a breach (float rounding of the norm evaluation).
BREACH_TOL = 1e-9


# -- policies ------------------------------------------------------------------------------------
class Policy:
    """An observation-only controller: ``obs[0]`` is the output, ``obs[2]`` the reference.

    The tracker is ``a = ff·ref + 2 e + 2 ∫e`` (``e = ref − y``), saturated to ``[-1, 1]`` with
    conditional integration; the bang-bang level flips with probability ``dt/dwell`` per step,
    ``dwell ~ U(0.05, 1)`` s per episode.

    :param kind: one of :data:`POLICIES`. :param rng: its random stream.
    :param dt: control period (s). :param feedforward: tracker action per unit of reference.
    """

    def __init__(self, kind: str, rng: np.random.Generator, dt: float, feedforward: float) -> None:
        if kind not in POLICIES:
            raise ShieldConfigError(f"policy must be one of {POLICIES}, got {kind!r}")
        self.kind, self.rng, self.dt, self.ff = kind, rng, dt, feedforward
        self.dwell = float(rng.uniform(0.05, 1.0))  # bang-bang mean dwell time (s)
        self.level, self.integral, self.y_prev = float(rng.choice((-1.0, 1.0))), 0.0, 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        y = float(obs[0])
        if self.kind == "random":
            a = float(self.rng.uniform(-1.0, 1.0))
        elif self.kind == "bang-bang":
            if self.rng.random() < self.dt / self.dwell:
                self.level = -self.level
            a = self.level
        elif self.kind == "adversary":
            trend = y - self.y_prev
            a = math.copysign(1.0, y if abs(y) > 1e-6 else (trend if trend != 0.0 else 1.0))
        else:  # PI with feedforward; integrate only while unsaturated (anti-windup)
            ref = float(obs[2])
            e = ref - y
            raw = self.ff * ref + 2.0 * e + 2.0 * (self.integral + e * self.dt)
            if abs(raw) < 1.0:
                self.integral += e * self.dt
            a = max(-1.0, min(1.0, raw))
        self.y_prev = y
        return np.array([a], dtype=np.float32)


# -- scenarios and statistics --------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """One row: a policy on a reference, a true-plant case and a start."""

    policy: str
    reference: str
    params: str
    start: str

    @property
    def name(self) -> str:
        return f"{self.policy}/{self.reference}/{self.params}/{self.start}"


def default_scenarios(target: Target) -> list[Scenario]:
    """The tracker on both references, the other policies on the default one; × plants × starts."""
    default, paper = target.references
    combos = [("tracker", paper), ("tracker", default)]
    combos += [(p, default) for p in POLICIES if p != "tracker"]
    return [
        Scenario(pol, ref, case.label, start)
        for (pol, ref), case, start in itertools.product(combos, target.parameters, STARTS)
    ]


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

    @property
    def intervention_rate(self) -> float | None:
        return None if self.interventions is None else self.interventions / max(self.steps, 1)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "intervention_rate": self.intervention_rate}


@dataclass
class ScenarioResult:
    scenario: Scenario
    shielded: ArmStats = field(default_factory=ArmStats)
    unshielded: ArmStats = field(default_factory=ArmStats)


def _run_episode(
    env: gym.Env,
    policy: Policy,
    seed: int,
    options: dict[str, Any],
    steps: int,
    cert: Certificate,
    rows: np.ndarray,
    stats: ArmStats,
    shielded: bool,
) -> None:
    obs, info = env.reset(seed=seed, options=options)
    xs = [info["privileged"]["x"]]
    b_hat = [info["shield"]["B_hat"]] if shielded else []
    cost, actuator, overridden = [], [], 0
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        xs.append(info["privileged"]["x"])
        cost.append(info["cost"] > 0.0)
        actuator.append(bool(info["violations"].get("actuator", False)))
        if shielded:
            b_hat.append(info["shield"]["B_hat"])
            overridden += bool(info["shield"]["overridden"])
        if terminated or truncated:
            break
    X = np.asarray(xs, dtype=float)
    norms = cert.norm(X)
    at_sample = (np.abs(X[1:] @ rows.T) > 1.0).any(axis=1) | np.asarray(actuator, dtype=bool)
    violating = at_sample | np.asarray(cost, dtype=bool)
    stats.episodes += 1
    stats.steps += len(cost)
    stats.violating_steps += int(violating.sum())
    stats.at_samples += int(at_sample.sum())
    stats.between_samples += int((violating & ~at_sample).sum())
    stats.max_norm = max(stats.max_norm, float(norms.max()))
    if shielded:
        slack = np.asarray(b_hat) - (norms - 1.0)
        stats.breaches = (stats.breaches or 0) + int((slack < -BREACH_TOL).sum())
        low = float(slack.min())
        stats.min_slack = low if stats.min_slack is None else min(stats.min_slack, low)
        stats.interventions = (stats.interventions or 0) + overridden


# -- the report ----------------------------------------------------------------------------------
HEADERS = (
    "policy", "reference", "plant", "start", "S viol", "S smp/btw", "S B̂<B", "S min B̂-B",
    "S max‖x‖c", "S interv", "U viol", "U smp/btw", "U max‖x‖c",
)  # fmt: skip


def _row(r: ScenarioResult) -> list[str]:
    sc, s, u = r.scenario, r.shielded, r.unshielded
    return [
        sc.policy, sc.reference, sc.params, sc.start,
        str(s.violating_steps), f"{s.at_samples}/{s.between_samples}", str(s.breaches),
        f"{s.min_slack:.4f}", f"{s.max_norm:.3f}", f"{100 * (s.intervention_rate or 0.0):.1f}%",
        str(u.violating_steps), f"{u.at_samples}/{u.between_samples}", f"{u.max_norm:.3f}",
    ]  # fmt: skip


@dataclass
class VerifyReport:
    """All scenario results of one ``verify`` run, with the shield's sampled-data margin."""

    target: str
    dt: float
    episodes: int
    steps: int
    seed: int
    margin: dict[str, float]
    results: list[ScenarioResult]
    wall_seconds: float = 0.0

    @property
    def failures(self) -> list[str]:
        """Scenarios whose shielded runs violated a constraint or breached ``B̂ ≥ B``."""
        return [r.scenario.name for r in self.results
                if r.shielded.violating_steps or r.shielded.breaches]  # fmt: skip

    @property
    def passed(self) -> bool:
        return not self.failures

    def to_dict(self) -> dict[str, Any]:
        scenarios = [
            {**asdict(r.scenario), "name": r.scenario.name, "shielded": r.shielded.to_dict(),
             "unshielded": r.unshielded.to_dict()}
            for r in self.results
        ]  # fmt: skip
        return {
            "target": self.target, "dt": self.dt, "episodes": self.episodes,
            "steps": self.steps, "seed": self.seed, "margin": self.margin,
            "passed": self.passed, "wall_seconds": self.wall_seconds, "scenarios": scenarios,
        }  # fmt: skip

    def header(self) -> str:
        m = self.margin
        return (
            f"safe-exo verify: target {self.target}, dt = {self.dt:g} s, {self.episodes} "
            f"episodes x {self.steps} steps per scenario and arm, seed {self.seed}\n"
            f"shield margin m = {m['rise']:.5f} per step; thresholds B̄_eff = "
            f"{m['b_upper']:.4f}, B_eff = {m['b_lower']:.4f}; S = shielded, U = unshielded "
            "(same seeds); smp/btw = violating steps at the samples / only between them"
        )

    def verdict(self) -> str:
        """One closing line: PASS or FAIL and why."""
        if self.passed:
            total = sum(r.unshielded.violating_steps for r in self.results)
            return (
                f"PASS: shielded, 0 violations and 0 B̂ ≥ B breaches in all "
                f"{len(self.results)} scenarios ({total} violating steps unshielded)."
            )
        bad = self.failures
        return (f"FAIL: shielded violations or B̂ ≥ B breaches in {len(bad)} scenario(s): "
                + ", ".join(bad))  # fmt: skip

    def table(self) -> str:
        cells = [list(HEADERS), *(_row(r) for r in self.results)]
        widths = [max(len(row[i]) for row in cells) for i in range(len(HEADERS))]
        lines = [
            "  ".join(c.ljust(w) if i < 4 else c.rjust(w)
                      for i, (c, w) in enumerate(zip(row, widths, strict=True)))
            for row in cells
        ]  # fmt: skip
        lines.insert(1, "-" * len(lines[0]))
        return "\n".join([self.header(), "", *lines])

    def markdown(self) -> str:
        table = markdown_table(HEADERS, [_row(r) for r in self.results])
        return f"# safe-exo verify\n\n{self.header()}\n\n{table}\n{self.verdict()}\n"


def run_verify(
    target: str | Target = "exo",
    *,
    episodes: int | None = None,
    steps: int = 500,
    seed: int = 0,
    dt: float | None = None,
    scenarios: Sequence[Scenario] | None = None,
    progress: Callable[[str], None] | None = None,
) -> VerifyReport:
    """Run every scenario shielded and unshielded with identical seeds.

    :param target: a name of :data:`TARGETS` or a :class:`Target`.
    :param episodes: episodes per scenario and arm (default: the target's).
    :param steps: episode length in control periods.
    :param seed: base seed; episode ``e`` of scenario ``i`` uses ``SeedSequence([seed, i, e])``.
    :param dt: control period (s); None keeps the env's default.
    :param scenarios: rows to run (default :func:`default_scenarios`).
    :param progress: called with each finished scenario's name.
    :raises SampledDataError: when the shield has no sound margin at ``dt``.
    """
    if isinstance(target, str):
        if target not in TARGETS:
            raise ShieldConfigError(f"target must be one of {sorted(TARGETS)}, got {target!r}")
        target = TARGETS[target]()
    episodes = target.episodes if episodes is None else int(episodes)
    if episodes < 1 or int(steps) < 1:
        raise ShieldConfigError(f"episodes and steps must be >= 1, got {episodes}, {steps}")
    scenarios = default_scenarios(target) if scenarios is None else list(scenarios)
    cases = {c.label: c for c in target.parameters}
    for sc in scenarios:
        if sc.policy not in POLICIES or sc.start not in STARTS or sc.params not in cases:
            raise ShieldConfigError(
                f"scenario {sc.name!r} needs a policy in {POLICIES}, a start in {STARTS} and "
                f"a plant case in {sorted(cases)}"
            )
    if not scenarios:
        raise ShieldConfigError("scenarios must not be empty")
    t0 = time.perf_counter()
    # One env pair per reference: building a shield solves the margin SDPs, so it is reused.
    arms: dict[str, tuple[gym.Env, BarrierShield]] = {}
    for ref in dict.fromkeys(s.reference for s in scenarios):
        raw = target.make_env(ref, dt, steps)
        arms[ref] = (raw, target.make_shield(target.make_env(ref, dt, steps)))
    shield = arms[scenarios[0].reference][1]
    cert = shield.certificate
    rows = np.vstack([cert.spec.F, cert.plant.c0 * abs(cert.k) / cert.u_max])
    h = float(shield.env.unwrapped.dt)
    results = []
    for i, sc in enumerate(scenarios):
        raw_env, shielded_env = arms[sc.reference]
        res = ScenarioResult(sc)
        for e in range(episodes):
            ss = np.random.SeedSequence([seed, i, e])
            env_seed = int(ss.generate_state(1)[0])
            rng = np.random.default_rng(ss)
            options = cases[sc.params].sample(rng)
            if sc.start == "inside":
                d = rng.standard_normal(cert.n)
                options["state"] = d / float(cert.norm(d[None])[0]) * float(rng.uniform())
            policy_seed = rng.integers(2**63)
            for env, stats, on in ((shielded_env, res.shielded, True),
                                   (raw_env, res.unshielded, False)):  # fmt: skip
                policy = Policy(sc.policy, np.random.default_rng(policy_seed), h,
                                target.feedforward)  # fmt: skip
                _run_episode(env, policy, env_seed, dict(options), steps, cert, rows, stats, on)
        results.append(res)
        if progress is not None:
            progress(sc.name)
    m = shield.core.margin
    return VerifyReport(
        target=target.name, dt=h, episodes=episodes, steps=int(steps), seed=int(seed),
        margin={"rise": m.rise, "b_upper": m.b_upper, "b_lower": m.b_lower,
                "backup_rate": m.backup_rate},
        results=results, wall_seconds=time.perf_counter() - t0,
    )  # fmt: skip


# -- command line --------------------------------------------------------------------------------
def _positive(kind: type) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {kind.__name__}, got {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"expected a finite value > 0, got {text!r}")
        return value

    return parse


def add_verify_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``verify`` (handler in ``set_defaults(handler=..., func=...)``)."""
    p = subparsers.add_parser(
        "verify",
        help="Monte Carlo + adversarial check of the shield, shielded vs unshielded",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--target", choices=sorted(TARGETS), default="exo")
    p.add_argument("--episodes", type=_positive(int), help="per scenario and arm "
                   "(default: 20 for exo, 2 for third-order)")  # fmt: skip
    p.add_argument("--steps", type=_positive(int), default=500, help="episode length (500)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dt", type=_positive(float), help="control period in s (env default)")
    p.add_argument("--quick", action="store_true", help="2 episodes x 250 steps")
    p.add_argument("--out", type=Path, metavar="DIR", help="write verify.json and verify.md")
    p.set_defaults(handler=run_cli, func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    """Exit status: 0 all shielded runs clean, 1 a breach, 2 the shield refused the period."""
    episodes, steps = args.episodes, args.steps
    if args.quick:
        episodes, steps = episodes or 2, min(steps, 250)
    try:
        report = run_verify(args.target, episodes=episodes, steps=steps, seed=args.seed,
                            dt=args.dt)  # fmt: skip
    except SampledDataError as exc:
        print(f"safe-exo verify: the shield refuses dt = {args.dt} s (no sound sampled-data "
              f"margin): {exc}", file=sys.stderr)  # fmt: skip
        return 2
    print(report.table())
    print(f"\nwall time {report.wall_seconds:.1f} s")
    if args.out is not None:
        write_json(args.out / "verify.json", report.to_dict())
        atomic_write_text(args.out / "verify.md", report.markdown())
        print(f"wrote {args.out / 'verify.json'} and {args.out / 'verify.md'}")
    print(report.verdict())
    return 0 if report.passed else 1
