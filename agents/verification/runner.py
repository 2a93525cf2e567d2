"""Scenarios of ``safe-exo verify`` and their episodes, run as batches of a vector env.

Episode ``e`` of a scenario owns the streams spawned from
``SeedSequence(seed, spawn_key=(crc32(episode_name), e))`` (:func:`scenario_key` of the
scenario's ``policy/reference/plant/start``): one seeds the env (true-parameter draws of the
env, reference), one draws the reset options (true plant, start), one drives the policy. An
episode's figures thus depend neither on the batch it runs in, nor on the batch size, nor on
which other scenarios run; both arms of a scenario (shielded, unshielded) see the same seeds,
and so does the same scenario under every shield setting (the setting is not in the key), so
that the settings are compared on identical episodes. The per-step figures are
computed batched from ``info`` (``cost``, ``violations``, ``privileged``, ``shield``); only
the evaluation reads ``info["privileged"]``, never the shield or the policy.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import itertools
import time
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from gymnasium.vector import VectorEnv

from agents.errors import AgentInputError
from agents.verification.figures import constraint_rows, first_at, step_costs, true_state
from agents.verification.policies import BatchPolicy
from agents.verification.targets import PAPER_BACKUP, Target
from shields import Certificate, VectorBarrierShield
from shields.errors import InconsistentDataWarning

#: ``B̂ < B − BREACH_TOL`` counts as a breach (float rounding of the norm evaluation).
BREACH_TOL = 1e-9
#: The per-episode figures of one arm (``breaches``, ``min_slack``, ``interventions`` and
#: the monitor's: shielded only; ``state_checked``: 1 when the env reports its true state,
#: else the figures that need it are not checked). The consistency monitor's
#: (:mod:`shields.monitor`): ``inconsistencies`` (failed checks, the reset's included),
#: ``first_flag`` (the step of the first, 0 for the reset's, −1 none), ``first_failure`` (the
#: first step that violates or breaks ``B̂ ≥ B``, −1 none), ``first_violation`` (the first
#: that violates a constraint, −1 none), ``backup_steps`` (steps in backup).
FIGURES = (
    "state_checked",
    "steps",
    "violating_steps",
    "at_samples",
    "between_samples",
    "max_norm",
    "breaches",
    "min_slack",
    "interventions",
    "inconsistencies",
    "first_flag",
    "first_failure",
    "first_violation",
    "backup_steps",
)
#: The figures of the shielded arm alone.
SHIELDED_ONLY = FIGURES[6:]


@dataclass(frozen=True)
class Scenario:
    """One row: a policy on a reference, a true-plant case and a start, under a shield setting
    (a :class:`agents.verification.targets.ShieldCase` label of the target)."""

    policy: str
    reference: str
    params: str
    start: str
    shield: str = PAPER_BACKUP

    @property
    def episode_name(self) -> str:
        """``policy/reference/plant/start``: what keys the episodes' seeds."""
        return f"{self.policy}/{self.reference}/{self.params}/{self.start}"

    @property
    def name(self) -> str:
        """:attr:`episode_name`, then ``/shield`` for a setting other than the paper's backup.

        The paper's backup keeps the four-part name, so a pattern naming the four parts (as
        ``benchmarks/bench_verify.py`` does) selects that row alone, as it did before the shield
        setting became part of a scenario.
        """
        base = self.episode_name
        return base if self.shield == PAPER_BACKUP else f"{base}/{self.shield}"


def default_scenarios(target: Target) -> list[Scenario]:
    """The tracker on every reference, the other policies on the default one; × plants × starts,
    under the target's first shield setting; then the scenarios inside the guarantee again under
    each further setting.

    The group outside the guarantee runs under every setting too: the monitor's detection is
    reported under the paper's backup and under the shielded arm's setting.

    :param target: the target whose references, plant cases, starts and shield settings are
        combined.
    """
    default = target.references[0]
    combos = [
        ("tracker", ref) for ref in reversed(target.references) if "tracker" in target.policies
    ]
    combos += [(p, default) for p in target.policies if p != "tracker"]
    first, *others = target.shields
    rows = [
        Scenario(pol, ref, case.label, start, first.label)
        for (pol, ref), case, start in itertools.product(combos, target.parameters, target.starts)
    ]
    return rows + [dataclasses.replace(s, shield=case.label) for case in others for s in rows]


def check_scenarios(target: Target, scenarios: Sequence[Scenario]) -> None:
    """Refuse an empty list or a scenario naming something the target lacks.

    :param target: the target the scenarios run on.
    :param scenarios: the rows to check.
    :raises AgentInputError: naming the scenario and what the target lacks.
    """
    if not scenarios:
        raise AgentInputError("scenarios must not be empty")
    cases = {c.label for c in target.parameters}
    shields = [c.label for c in target.shields]
    for sc in scenarios:
        if (
            sc.policy not in target.policies
            or sc.start not in target.starts
            or sc.params not in cases
            or sc.reference not in target.references
            or sc.shield not in shields
        ):
            raise AgentInputError(
                f"scenario {sc.name!r} needs a policy in {target.policies}, a reference in "
                f"{target.references}, a plant case in {sorted(cases)}, a start in "
                f"{target.starts} and a shield setting in {shields}, got shield {sc.shield!r}"
            )


@dataclass(frozen=True)
class Episode:
    """One planned episode: where it belongs and what it starts from."""

    scenario: int
    index: int
    env_seed: int
    options: dict[str, np.ndarray | float]
    policy_seed: np.random.SeedSequence


def scenario_key(scenario: Scenario) -> int:
    """The first spawn key of a scenario's episodes: CRC-32 of its :attr:`Scenario.episode_name`
    (stable across runs, and the same under every shield setting).

    :param scenario: the scenario.
    """
    return zlib.crc32(scenario.episode_name.encode("utf-8"))


def select_scenarios(scenarios: Sequence[Scenario], pattern: str) -> list[Scenario]:
    """The scenarios whose name ``policy/reference/plant/start[/shield]`` matches a shell pattern.

    :param scenarios: the candidates.
    :param pattern: e.g. ``"adversary/*"``, ``"*/kh=12/inside"`` (the paper's backup only: other
        shield settings append their label) or ``"*/band*"``.
    :raises AgentInputError: when none matches.
    """
    chosen = [s for s in scenarios if fnmatch.fnmatchcase(s.name, pattern)]
    if not chosen:
        names = ", ".join(s.name for s in scenarios)
        raise AgentInputError(f"--scenario {pattern!r} matches none of: {names}")
    return chosen


def plan_episode(
    target: Target, scenario: Scenario, i: int, e: int, seed: int, cert: Certificate
) -> Episode:
    """Episode ``e`` of scenario ``i``: its env seed, reset options and policy stream.

    :param target: gives the plant case's sampler.
    :param scenario: the scenario (its plant case and start; its episode name keys the
        streams).
    :param i: the scenario's index in the run (bookkeeping only).
    :param e: the episode's index within it.
    :param seed: the run's base seed (>= 0).
    :param cert: the certificate (``"inside"`` starts are drawn in its ``Ω_c``).
    """
    root = np.random.SeedSequence(seed, spawn_key=(scenario_key(scenario), e))
    env_ss, draw_ss, policy_ss = root.spawn(3)
    rng = np.random.default_rng(draw_ss)
    case = next(c for c in target.parameters if c.label == scenario.params)
    options: dict[str, np.ndarray | float] = dict(case.sample(rng))
    if "inside" in target.starts:  # "rest" is the zero state, set explicitly for batching
        x0 = np.zeros(cert.n)
        if scenario.start == "inside":  # x0 = r·d/‖d‖_c, r ~ U(0, 1): inside Ω_c (ε̄0 = 1)
            d = rng.standard_normal(cert.n)
            x0 = d / float(cert.norm(d[None])[0]) * float(rng.uniform())
        options["state"] = x0
    return Episode(i, e, int(env_ss.generate_state(1)[0]), options, policy_ss)


def run_arm(
    env: VectorEnv,
    episodes: Sequence[Episode],
    kinds: Sequence[str],
    steps: int,
    cert: Certificate,
    feedforward: float,
    dt: float,
    output_index: int = 0,
) -> dict[str, np.ndarray]:
    """Run one batch of episodes (one per sub-env) through one arm; per-episode figures.

    Each episode runs until it ends (at most ``steps``): the sub-env's later steps (autoreset)
    are not counted.

    :param env: the vector env, shielded (:class:`VectorBarrierShield`) or not.
    :param episodes: one planned episode per sub-env.
    :param kinds: each episode's policy.
    :param steps: the episode length.
    :param cert: the certificate whose norm ``‖x‖_c`` and rows the figures use.
    :param feedforward: the tracker's feedforward.
    :param dt: control period (s).
    :param output_index: where the observation holds the output ``y`` (for the policies).
    :returns: arrays ``(len(episodes),)`` named by :data:`FIGURES` (shielded figures absent
        for an unshielded arm).
    :raises AgentInputError: if the env reports ``info['privileged']['x']`` at reset but not
        after a step.
    """
    shielded = isinstance(env, VectorBarrierShield)
    keys = {k for ep in episodes for k in ep.options}
    options = {
        k: np.stack([np.asarray(ep.options[k], dtype=float) for ep in episodes])
        for k in sorted(keys)
    } or None
    rngs = [np.random.default_rng(ep.policy_seed) for ep in episodes]
    policy = BatchPolicy(kinds, rngs, dt, feedforward, output_index=output_index)
    obs, info = env.reset(seed=[ep.env_seed for ep in episodes], options=options)
    rows = constraint_rows(cert)
    n = len(episodes)
    x = true_state(info)
    checked = x is not None
    fig = {k: np.zeros(n, dtype=np.int64) for k in FIGURES}
    fig["state_checked"][:] = checked
    fig["max_norm"] = cert.norm(x) if checked else np.full(n, np.nan)
    if shielded:
        fig["min_slack"] = np.full(n, np.nan)
        fig["first_failure"][:] = -1
        fig["first_violation"][:] = -1
        flagged = ~np.asarray(info["shield"]["consistent"], dtype=bool)
        fig["inconsistencies"] += flagged
        fig["first_flag"] = np.where(flagged, 0, -1)
        if checked:
            # B̂(0) of the reset sample: from the info once the wrapper reports it there.
            b_hat = info["shield"]["B_hat"] if "shield" in info else env.core.b_hat
            slack = b_hat - (fig["max_norm"] - 1.0)
            fig["min_slack"] = slack
            fig["breaches"] += slack < -BREACH_TOL
            fig["first_failure"][slack < -BREACH_TOL] = 0
    alive = np.ones(n, dtype=bool)  # `where=alive`: a sub-env's autoreset steps do not count
    for k in range(1, steps + 1):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        costly, at_sample = step_costs(info)
        if checked:
            x = true_state(info)
            if x is None:
                raise AgentInputError(
                    "the env reported info['privileged']['x'] at reset but not after a step"
                )
            norm = cert.norm(x)
            # (r, n) from the (n, d) batch: the transposed product reads x's rows contiguously.
            at_sample = at_sample | (np.abs(rows @ x.T).max(axis=0) > 1.0)
            np.maximum(fig["max_norm"], norm, out=fig["max_norm"], where=alive)
        violating = at_sample | costly
        np.add(fig["steps"], 1, out=fig["steps"], where=alive)
        np.add(fig["violating_steps"], violating, out=fig["violating_steps"], where=alive)
        np.add(fig["at_samples"], at_sample, out=fig["at_samples"], where=alive)
        between = violating & ~at_sample
        np.add(fig["between_samples"], between, out=fig["between_samples"], where=alive)
        if shielded:
            s = info["shield"]
            failing = violating
            if checked:
                slack = s["B_hat"] - (norm - 1.0)
                failing = failing | (slack < -BREACH_TOL)
                np.add(fig["breaches"], slack < -BREACH_TOL, out=fig["breaches"], where=alive)
                np.minimum(fig["min_slack"], slack, out=fig["min_slack"], where=alive)
            overridden = np.asarray(s["overridden"], dtype=bool)
            np.add(fig["interventions"], overridden, out=fig["interventions"], where=alive)
            np.add(fig["backup_steps"], s["active"], out=fig["backup_steps"], where=alive)
            flagged = ~np.asarray(s["consistent"], dtype=bool)
            np.add(fig["inconsistencies"], flagged, out=fig["inconsistencies"], where=alive)
            first_at(fig["first_flag"], flagged & alive, k)
            first_at(fig["first_failure"], failing & alive, k)
            first_at(fig["first_violation"], violating & alive, k)
        alive &= ~(np.asarray(terminated) | np.asarray(truncated))
        if not alive.any():
            break
    if not shielded:
        for key in SHIELDED_ONLY:
            del fig[key]
    return fig


def shield_summary(shield: VectorBarrierShield) -> dict[str, float | None]:
    """What a shield setting resolved to: ``ε̄0`` (after the env's interface), the band's rate
    ``r`` (None: the paper's backup), its half-width ``δ̄`` (0: none) and the switch
    thresholds in use (``B̄_eff``, ``B_eff``).

    :param shield: the shield built for the setting.
    """
    rate, margin = shield.settings.backup_band_rate, shield.core.margin
    return {
        "eps0_bound": float(shield.settings.eps0_bound),
        "backup_band_rate": None if rate is None else float(rate),
        "band": float(margin.band),
        "b_upper": float(margin.b_upper),
        "b_lower": float(margin.b_lower),
    }


@dataclass(frozen=True)
class BatchResult:
    """Per-episode figures of a batch, both arms, the wall and CPU time of its shielded arm
    (the CPU time of this process: robust to other processes on a shared machine), and its
    shield setting's label and :func:`shield_summary`."""

    pairs: tuple[tuple[int, int], ...]
    shielded: dict[str, np.ndarray]
    unshielded: dict[str, np.ndarray]
    shielded_seconds: float
    shielded_cpu_seconds: float
    shield: str = PAPER_BACKUP
    shield_summary: dict[str, float | None] = field(default_factory=dict)


def run_batch(
    target: Target,
    venv: VectorEnv,
    shield: VectorBarrierShield,
    scenarios: Sequence[Scenario],
    pairs: Sequence[tuple[int, int]],
    *,
    steps: int,
    seed: int,
) -> BatchResult:
    """Both arms of a batch of episodes ``(scenario index, episode index)``, same seeds.

    :param target: the target (plant cases, feedforward).
    :param venv: the raw vector env, with ``len(pairs)`` sub-envs.
    :param shield: ``venv`` behind its shield, built with the batch's shield setting.
    :param scenarios: the scenarios the indices refer to.
    :param pairs: the episodes of the batch (all of one shield setting).
    :param steps: episode length.
    :param seed: base seed.
    :raises AgentInputError: if the scenarios of a batch mix shield settings.
    """
    labels = sorted({scenarios[i].shield for i, _ in pairs})
    if len(labels) != 1:  # the batch has one shield, so its episodes must share one setting
        raise AgentInputError(f"a batch runs one shield setting, got {labels}")
    cert = shield.certificate
    episodes = [plan_episode(target, scenarios[i], i, e, seed, cert) for i, e in pairs]
    kinds = [scenarios[i].policy for i, _ in pairs]
    dt = float(shield.interface.dt)
    args = (episodes, kinds, steps, cert, target.feedforward, dt, target.output_index)
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():  # a case run with on_inconsistency="warn" is counted
        warnings.simplefilter("ignore", InconsistentDataWarning)
        shielded = run_arm(shield, *args)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    unshielded = run_arm(venv, *args)
    summary = shield_summary(shield)
    return BatchResult(tuple(pairs), shielded, unshielded, wall, cpu, labels[0], summary)
