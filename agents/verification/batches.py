"""The run of ``safe-exo verify``: every scenario's episodes in batches, over worker processes.

:func:`run_verify` plans the episodes of all scenarios (:mod:`agents.verification.runner`) as
batches
of one vector env each, grouped so that a worker builds an env only when the reference or the
plant case's env arguments change and a shield only when the env or the shield setting does,
hands the batches to worker processes (spawned, so a threaded parent is never forked), and
collects the per-episode figures, episodes in order, into one
:class:`agents.verification.report.VerifyReport`. The command line is
:mod:`agents.verification.verify`.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from agents.backends import run_local
from agents.errors import AgentInputError
from agents.progress import Progress
from agents.verification.defaults import NUM_ENVS, PARALLEL_STEPS
from agents.verification.report import ArmStats, ScenarioResult, VerifyReport
from agents.verification.runner import (
    BatchResult,
    Scenario,
    check_scenarios,
    default_scenarios,
    run_batch,
    select_scenarios,
)
from agents.verification.targets import TARGETS, Target


def _env_group(target: Target, scenario: Scenario) -> str | None:
    """The plant case whose env arguments or shield keywords the scenario needs (``None``:
    the target's env and shield)."""
    case = next(c for c in target.parameters if c.label == scenario.params)
    return case.label if case.env_kwargs or case.shield_settings else None


class Batch(NamedTuple):
    """Episodes ``(scenario index, episode index)`` run in one vector env under one shield."""

    reference: str
    group: str | None
    shield: str
    pairs: list[tuple[int, int]]


def _batches(
    target: Target, scenarios: Sequence[Scenario], episodes: int, num_envs: int
) -> list[Batch]:
    """The episodes grouped by reference, env and shield setting, in batches of ``num_envs``;
    the settings of one env are adjacent, so that a worker builds that env once for them."""
    out = []
    envs = dict.fromkeys((s.reference, _env_group(target, s)) for s in scenarios)
    shields = dict.fromkeys(s.shield for s in scenarios)
    for (ref, group), shield in itertools.product(envs, shields):
        pairs = [
            (i, e)
            for i, s in enumerate(scenarios)
            if (s.reference, _env_group(target, s), s.shield) == (ref, group, shield)
            for e in range(episodes)
        ]
        out += [
            Batch(ref, group, shield, pairs[j : j + num_envs])
            for j in range(0, len(pairs), num_envs)
        ]
    return out


class Share(NamedTuple):
    """One worker's work: its batches, and what every batch needs."""

    worker: int
    target: Any  # a Target (in this process) or a picklable function returning one
    batches: Sequence[Batch]
    scenarios: Sequence[Scenario]
    dt: float | None
    steps: int
    seed: int


def _run_share(share: Share, queue: Any = None) -> list[BatchResult]:
    """:func:`_run_batches` of a share, reporting ``("worker w", episodes done)`` on
    ``queue`` after each batch (the shape :func:`agents.backends.run_local` drains)."""
    done = [0]

    def report(batch: Batch) -> None:
        done[0] += len(batch.pairs)
        if queue is not None:
            queue.put((f"worker {share.worker}", done[0]))

    return _run_batches(
        share.target, share.batches, share.scenarios, share.dt, share.steps, share.seed, report
    )


def _run_batches(
    target: Target | Callable[[], Target],
    batches: Sequence[Batch],
    scenarios: Sequence[Scenario],
    dt: float | None,
    steps: int,
    seed: int,
    report: Callable[[Batch], None] | None = None,
) -> list[BatchResult]:
    """One worker's share: its batches in turn, one env per reference, env and size, and one
    shield per env and setting; ``report(batch)`` after each."""
    if not isinstance(target, Target):
        target = target()
    kwargs = {c.label: c.env_kwargs for c in target.parameters}
    case_settings = {c.label: c.shield_settings for c in target.parameters}
    settings = {c.label: c.settings for c in target.shields}
    key, venv, shield_key, shield = None, None, None, None
    results = []
    for ref, group, label, pairs in batches:  # grouped: only the current env is kept
        if key != (ref, group, len(pairs)):
            if venv is not None:
                venv.close()
            key = (ref, group, len(pairs))
            extra = kwargs[group] if group is not None else {}
            venv = target.make_vec_env(ref, dt, steps, len(pairs), **extra)
        if shield_key != (key, label):  # a band costs about 1 s of SDPs: built once per env
            shield_key = (key, label)
            extra = case_settings[group] if group is not None else {}
            shield = target.make_shield(venv, **{**settings[label], **extra})
        results.append(run_batch(target, venv, shield, scenarios, pairs, steps=steps, seed=seed))
        if report is not None:
            report(Batch(ref, group, label, pairs))
    if venv is not None:
        venv.close()
    return results


def _positive_int(name: str, value: Any) -> int:
    if not (isinstance(value, int | np.integer) and not isinstance(value, bool) and value >= 1):
        raise AgentInputError(f"{name} must be an int >= 1, got {value!r}")
    return int(value)


def run_verify(
    target: str | Target | Callable[[], Target] = "exo",
    *,
    episodes: int | None = None,
    steps: int = 500,
    seed: int = 0,
    dt: float | None = None,
    scenarios: Sequence[Scenario] | None = None,
    num_envs: int = NUM_ENVS,
    workers: int | None = 1,
    select: str | None = None,
    progress: bool = False,
) -> VerifyReport:
    """Run every scenario shielded and unshielded with identical seeds.

    :param target: a name of :data:`TARGETS`, a :class:`Target` (it runs in this process
        only: its factories need not pickle) or a picklable function returning one (built
        again in every worker).
    :param episodes: episodes per scenario and arm (default: the target's).
    :param steps: episode length in control periods.
    :param seed: base seed (>= 0); episode ``e`` of a scenario draws from
        ``SeedSequence(seed, spawn_key=(crc32(episode_name), e))``, the same under every shield
        setting (see :mod:`agents.verification.runner`).
    :param dt: control period (s); None keeps the env's default.
    :param scenarios: rows to run (default :func:`default_scenarios`).
    :param num_envs: sub-envs per batch (the per-episode figures do not depend on it).
    :param workers: worker processes; None picks ``min(2, cores)`` for large runs, else 1.
    :param select: a shell pattern on the scenario names (``"adversary/*"``); None runs all.
    :param progress: show the episodes done (both arms of an episode count as one), rate and
        ETA (:mod:`agents.progress`: a bar on a terminal, else lines and a heartbeat).
    :raises SampledDataError: when the shield has no sound margin at ``dt``.
    """
    factory: Callable[[], Target] | None = None
    if isinstance(target, str):
        if target not in TARGETS:
            raise AgentInputError(f"target must be one of {sorted(TARGETS)}, got {target!r}")
        target = TARGETS[target]
    if not isinstance(target, Target):
        factory = target
        target = factory()
    episodes = _positive_int("episodes", target.episodes if episodes is None else episodes)
    steps = _positive_int("steps", steps)
    num_envs = _positive_int("num_envs", num_envs)
    if not (isinstance(seed, int | np.integer) and seed >= 0):
        raise AgentInputError(f"seed must be an int >= 0, got {seed!r}")
    scenarios = default_scenarios(target) if scenarios is None else list(scenarios)
    if select is not None:
        scenarios = select_scenarios(scenarios, select)
    check_scenarios(target, scenarios)
    t0 = time.perf_counter()
    # A one-env shield first: it refuses an unsound period before any worker starts, and its
    # margin and certificate are the report's.
    probe = target.make_vec_env(scenarios[0].reference, dt, steps, 1)
    shield = target.make_shield(probe)
    m, h = shield.core.margin, float(shield.interface.dt)
    probe.close()
    batches = _batches(target, scenarios, episodes, num_envs)
    if workers is None:
        big = 2 * len(scenarios) * episodes * steps >= PARALLEL_STEPS
        workers = min(2, len(os.sched_getaffinity(0))) if big else 1
    workers = min(_positive_int("workers", workers), len(batches))
    if factory is None:
        workers = 1  # a Target instance need not pickle: it runs here
    common = (scenarios, dt, steps, int(seed))
    shares = [
        Share(w, target if workers == 1 else factory, batches[w::workers], *common)
        for w in range(workers)
    ]
    seen: dict[str, int] = {}
    bar = Progress(
        "verify",
        sum(len(b.pairs) for b in batches),
        "episodes",
        enabled=progress,
        detail=lambda: ", ".join(f"{k}: {v:,}" for k, v in sorted(seen.items())),
    )

    def hook(name: str, episodes: int) -> None:
        seen[name] = episodes
        bar.update_to(sum(seen.values()))

    done: list[list[BatchResult]] = [[] for _ in shares]
    with bar:
        for index, output in run_local(_run_share, shares, workers=workers, progress=hook):
            if isinstance(output, BaseException):
                raise output
            done[index] = output
            bar.finished(f"worker {index} finished its {len(shares[index].batches)} batch(es)")
    flat = [r for share in done for r in share]
    results = _collect(target, scenarios, flat)
    # What each setting resolved to, in the order of the target's settings.
    resolved = {r.shield: r.shield_summary for r in flat}
    shields = {c.label: resolved[c.label] for c in target.shields if c.label in resolved}
    return VerifyReport(
        target=target.name,
        dt=h,
        episodes=episodes,
        steps=steps,
        seed=int(seed),
        margin={
            "rise": m.rise,
            "b_upper": m.b_upper,
            "b_lower": m.b_lower,
            "backup_rate": m.backup_rate,
        },
        results=results,
        wall_seconds=time.perf_counter() - t0,
        num_envs=num_envs,
        workers=workers,
        shielded_seconds=sum(r.shielded_seconds for s in done for r in s),
        shielded_cpu_seconds=sum(r.shielded_cpu_seconds for s in done for r in s),
        shields=shields,
    )


def _collect(
    target: Target, scenarios: Sequence[Scenario], batches: Sequence[BatchResult]
) -> list[ScenarioResult]:
    """Per-scenario results from the batches' per-episode figures, episodes in order; a
    scenario whose plant case is outside the guarantee is marked so."""
    cases = {c.label: c for c in target.parameters}
    pairs = np.concatenate([np.asarray(b.pairs, dtype=np.int64).reshape(-1, 2) for b in batches])
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))  # by scenario, then episode
    bounds = np.searchsorted(pairs[order, 0], np.arange(len(scenarios) + 1))
    arms = {
        arm: {
            k: np.concatenate([getattr(b, arm)[k] for b in batches])[order]
            for k in getattr(batches[0], arm)
        }
        for arm in ("shielded", "unshielded")
    }
    results = []
    for i, sc in enumerate(scenarios):
        case = cases[sc.params]
        res = ScenarioResult(sc, guaranteed=case.guaranteed, group=case.group)
        for arm, figs in arms.items():
            fig = {k: v[bounds[i] : bounds[i + 1]] for k, v in figs.items()}
            res.episodes[arm] = fig
            setattr(res, arm, ArmStats.from_episodes(fig))
        results.append(res)
    return results
