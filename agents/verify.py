"""``safe-exo verify``: a Monte Carlo and adversarial check of the shield's guarantee.

Every scenario (a row of the table) is run shielded and unshielded with identical seeds: the
same true parameters, initial state, reference and policy random stream. A scenario combines

* the true plant: at a vertex of the uncertainty polytope or drawn inside it;
* the start: at rest, or ``x0 = r·d/‖d‖_c`` with a random direction ``d`` and ``r ~ U(0, 1)``,
  i.e. inside the certified start set Ω_c (``ε̄0 = 1``), set through ``reset(options=...)``;
* the reference (the env's default, or the paper's ``1.2 sin(0.05·2π t)``);
* a policy that sees only the observation (:mod:`agents.verify_policies`).

The episodes run in batches of a vector env (``SafeExo-v0``'s native one) behind
:class:`shields.VectorBarrierShield`, spread over worker processes
(:mod:`agents.verify_runner`). Reported per arm (:mod:`agents.verify_report`): violating steps
(``info["cost"] > 0``), split into those where the true state at the sample (or the requested
input) breaks a constraint and those where only the env's between-sample check caught it;
breaches of ``B̂ ≥ B = ‖x‖_c − 1`` (shielded only); the smallest slack ``B̂ − B``; the largest
true ``‖x‖_c``; and the intervention rate. Evaluation reads ``info["privileged"]``; the shield
never does. A target is a vector-env factory, a shield factory and samplers of the true
parameters, so other plants plug in (see :data:`agents.targets.TARGETS`).

Outside the guarantee: the exo target also runs a time-varying true stiffness (``kh(t)
piecewise``, ``kh(t) rate-limited``: :mod:`safe_exo_env.schedules`), against the paper's
assumption of constant parameters. Those scenarios are a separate, labelled group whose
figures (violations, ``B̂ < B`` breaches) are reported but do not decide PASS or FAIL.

A user's own env (``--plant FILE.toml --env MODULE:CLASS``, :func:`agents.targets.user_target`)
needs only ``info["cost"]``: without ``info["privileged"]["x"]`` the violations are counted
through it (and the actuator flag if present), while ``B̂ < B`` and ``‖x‖_c`` are reported as
"not checked" and the verdict says so.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from agents.errors import AgentInputError
from agents.io import check_out_dir
from agents.targets import STARTS, TARGETS, Target, user_target
from agents.verify_policies import POLICIES, Policy
from agents.verify_report import ArmStats, ScenarioResult, VerifyReport
from agents.verify_runner import (
    BREACH_TOL,
    BatchResult,
    Scenario,
    check_scenarios,
    default_scenarios,
    run_batch,
    select_scenarios,
)
from shields.errors import SampledDataError
from shields.fileio import atomic_write_text, write_json

__all__ = [
    "BREACH_TOL",
    "POLICIES",
    "STARTS",
    "TARGETS",
    "ArmStats",
    "Policy",
    "Scenario",
    "ScenarioResult",
    "VerifyReport",
    "add_verify_parser",
    "default_scenarios",
    "run_cli",
    "run_verify",
]

#: Sub-envs per batch by default: large enough that numpy's per-call cost is amortised.
NUM_ENVS = 1024
#: Below this many env-steps (both arms) a second worker costs more than it saves.
PARALLEL_STEPS = 4_000_000


def _env_group(target: Target, scenario: Scenario) -> str | None:
    """The plant case whose env arguments the scenario needs (``None``: the target's env)."""
    case = next(c for c in target.parameters if c.label == scenario.params)
    return case.label if case.env_kwargs else None


def _batches(
    target: Target, scenarios: Sequence[Scenario], episodes: int, num_envs: int
) -> list[tuple[str, str | None, list[tuple[int, int]]]]:
    """The episodes ``(scenario, episode)`` grouped by reference and env, in batches of
    ``num_envs``."""
    out = []
    groups = dict.fromkeys((s.reference, _env_group(target, s)) for s in scenarios)
    for ref, group in groups:
        pairs = [
            (i, e)
            for i, s in enumerate(scenarios)
            if (s.reference, _env_group(target, s)) == (ref, group)
            for e in range(episodes)
        ]
        out += [(ref, group, pairs[j : j + num_envs]) for j in range(0, len(pairs), num_envs)]
    return out


def _run_batches(
    target: Target | Callable[[], Target],
    batches: Sequence[tuple[str, str | None, list[tuple[int, int]]]],
    scenarios: Sequence[Scenario],
    dt: float | None,
    steps: int,
    seed: int,
) -> list[BatchResult]:
    """One worker's share: its batches in turn, one env (and shield) per reference, env and
    size."""
    if not isinstance(target, Target):
        target = target()
    kwargs = {c.label: c.env_kwargs for c in target.parameters}
    key, venv, shield = None, None, None
    results = []
    for ref, group, pairs in batches:  # grouped: only the current env is kept
        if key != (ref, group, len(pairs)):
            if venv is not None:
                venv.close()
            key = (ref, group, len(pairs))
            extra = kwargs[group] if group is not None else {}
            venv = target.make_vec_env(ref, dt, steps, len(pairs), **extra)
            shield = target.make_shield(venv)
        results.append(run_batch(target, venv, shield, scenarios, pairs, steps=steps, seed=seed))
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
    progress: Callable[[str], None] | None = None,
) -> VerifyReport:
    """Run every scenario shielded and unshielded with identical seeds.

    :param target: a name of :data:`TARGETS`, a :class:`Target` (it runs in this process
        only: its factories need not pickle) or a picklable function returning one (built
        again in every worker).
    :param episodes: episodes per scenario and arm (default: the target's).
    :param steps: episode length in control periods.
    :param seed: base seed (>= 0); episode ``e`` of a scenario draws from
        ``SeedSequence(seed, spawn_key=(crc32(name), e))`` (see :mod:`agents.verify_runner`).
    :param dt: control period (s); None keeps the env's default.
    :param scenarios: rows to run (default :func:`default_scenarios`).
    :param num_envs: sub-envs per batch (the per-episode figures do not depend on it).
    :param workers: worker processes; None picks ``min(2, cores)`` for large runs, else 1.
    :param select: a shell pattern on the scenario names (``"adversary/*"``); None runs all.
    :param progress: called with a line after each worker's share is done.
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
    shares = [batches[w::workers] for w in range(workers)]
    common = (scenarios, dt, steps, int(seed))
    if workers == 1 or factory is None:
        workers = 1
        done = [_run_batches(target, batches, *common)]
    else:
        context = multiprocessing.get_context("spawn")  # no fork of a threaded parent
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            futures = [pool.submit(_run_batches, factory, share, *common) for share in shares]
            done = [f.result() for f in futures]
    if progress is not None:
        for w, share in enumerate(done):
            progress(f"worker {w}: {len(share)} batch(es)")
    results = _collect(target, scenarios, [r for share in done for r in share])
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
    )


def _collect(
    target: Target, scenarios: Sequence[Scenario], batches: Sequence[BatchResult]
) -> list[ScenarioResult]:
    """Per-scenario results from the batches' per-episode figures, episodes in order; a
    scenario whose plant case is outside the guarantee is marked so."""
    guaranteed = {c.label: c.guaranteed for c in target.parameters}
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
        res = ScenarioResult(sc, guaranteed=guaranteed[sc.params])
        for arm, figs in arms.items():
            fig = {k: v[bounds[i] : bounds[i + 1]] for k, v in figs.items()}
            res.episodes[arm] = fig
            setattr(res, arm, ArmStats.from_episodes(fig))
        results.append(res)
    return results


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


def _json_object(name: str, text: str | None) -> dict[str, Any]:
    """A JSON object option (``None``: empty)."""
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise AgentInputError(f"{name} must be a JSON object, got {text!r} ({exc})") from None
    if not isinstance(value, dict):
        raise AgentInputError(f"{name} must be a JSON object, got {text!r}")
    return value


def add_verify_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``safe-exo verify``.

    :param subparsers: the ``safe-exo`` command's subparsers.
    :return: the subcommand's parser (its handler is :func:`run_cli`).
    """
    p = subparsers.add_parser(
        "verify",
        help="Monte Carlo + adversarial check of the shield, shielded vs unshielded",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--target", choices=sorted(TARGETS), default="exo", help="a built-in target")
    p.add_argument(
        "--episodes",
        type=_positive(int),
        help="per scenario and arm (default: 20 for exo, 2 for third-order)",
    )
    p.add_argument("--steps", type=_positive(int), default=500, help="episode length")
    p.add_argument("--seed", type=int, default=0, help="base seed, >= 0")
    p.add_argument("--dt", type=_positive(float), help="control period in s (env default)")
    p.add_argument("--num-envs", type=_positive(int), default=NUM_ENVS, help="sub-envs per batch")
    p.add_argument(
        "--workers",
        type=_positive(int),
        help="worker processes (default: 2 on 2+ cores for 4e6 env-steps or more, else 1)",
    )
    p.add_argument(
        "--scenario",
        metavar="PATTERN",
        help="run only the scenarios whose name "
        "policy/reference/plant/start matches, e.g. 'adversary/*'",
    )
    p.add_argument("--quick", action="store_true", help="2 episodes x 250 steps")
    own = p.add_argument_group("your own env (instead of --target)")
    own.add_argument("--plant", type=Path, metavar="FILE.toml", help="the plant the shield assumes")
    own.add_argument(
        "--env", metavar="MODULE:CLASS", help="the env class, built as CLASS(**ENV_KWARGS)"
    )
    own.add_argument(
        "--env-kwargs", metavar="JSON", help="keyword arguments of the env class (default: none)"
    )
    own.add_argument(
        "--u-max",
        type=_positive(float),
        help="actuator limit (default: the env's shield_interface(), else the plant file's)",
    )
    own.add_argument(
        "--action-scale",
        type=float,
        help="u = scale * action (default: the env's shield_interface(), else 1)",
    )
    own.add_argument(
        "--output-index",
        type=int,
        help="y = obs[index] (default: the env's shield_interface(), else 0)",
    )
    own.add_argument("--certificate", type=Path, help="certificate file (default: synthesize)")
    p.add_argument("--out", type=Path, metavar="DIR", help="write verify.json and verify.md")
    p.set_defaults(handler=run_cli)
    return p


def run_cli(args: argparse.Namespace) -> int:
    """Exit status: 0 all shielded runs clean, 1 a breach, 2 the shield refused the period.

    Bad options raise :class:`AgentInputError` (``safe-exo`` prints it and exits with 2).

    :param args: the parsed ``verify`` options.
    """
    if args.out is not None:
        check_out_dir(args.out)
    episodes, steps = args.episodes, args.steps
    if args.quick:
        episodes, steps = episodes or 2, min(steps, 250)
    target: str | Callable[[], Target] = args.target
    dt = args.dt
    if (args.plant is None) != (args.env is None):
        raise AgentInputError(
            f"--plant and --env go together, got --plant {args.plant} and --env {args.env}"
        )
    if args.env is not None:
        env_kwargs = _json_object("--env-kwargs", args.env_kwargs)
        target = functools.partial(
            user_target,
            args.plant,
            args.env,
            dt=args.dt,
            u_max=args.u_max,
            action_scale=args.action_scale,
            output_index=args.output_index,
            certificate=args.certificate,
            env_kwargs=env_kwargs,
        )
        dt = None  # the env keeps its own period; --dt tells the shield what it is
    try:
        report = run_verify(
            target,
            episodes=episodes,
            steps=steps,
            seed=args.seed,
            dt=dt,
            num_envs=args.num_envs,
            workers=args.workers,
            select=args.scenario,
        )
    except SampledDataError as exc:
        print(
            f"safe-exo verify: the shield refuses dt = {args.dt} s (no sound sampled-data "
            f"margin): {exc}",
            file=sys.stderr,
        )
        return 2
    print(report.table())
    print(f"\n{report.throughput()}")
    if args.out is not None:
        write_json(args.out / "verify.json", report.to_dict())
        atomic_write_text(args.out / "verify.md", report.markdown())
        print(f"wrote {args.out / 'verify.json'} and {args.out / 'verify.md'}")
    print(report.verdict())
    return 0 if report.passed else 1
