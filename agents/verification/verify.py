"""``safe-exo verify``: a Monte Carlo and adversarial check of the shield's guarantee.

Every scenario (a row of the table) is run shielded and unshielded with identical seeds: the
same true parameters, initial state, reference and policy random stream. A scenario combines

* the true plant: at a vertex of the uncertainty polytope or drawn inside it;
* the start: at rest, or ``x0 = r·d/‖d‖_c`` with a random direction ``d`` and ``r ~ U(0, 1)``,
  i.e. inside the certified start set Ω_c (``ε̄0 = 1``), set through ``reset(options=...)``;
* the reference (the env's default, or the paper's ``1.2 sin(0.05·2π t)``);
* a policy that sees only the observation (:mod:`agents.verification.policies`);
* the shield setting (the table's shield column, :class:`agents.verification.targets.ShieldCase`):
  the
  paper's backup ``u = k·y_k`` and, for the exo target, the backup band at
  ``r =`` :data:`agents.verification.targets.BACKUP_BAND_RATE`, on the same episodes. Both take
  ``ε̄0`` from
  the env (``SafeExo-v0`` declares that it starts at rest: ``ε̄0 = 0``), or from ``‖x0‖_c`` of
  a start set through the reset options.

The episodes run in batches of a vector env (``SafeExo-v0``'s native one) behind
:class:`shields.VectorBarrierShield` (:mod:`agents.verification.runner`), spread over worker
processes
(:func:`run_verify`, :mod:`agents.verification.batches`); this module is the command line. Reported
per arm (:mod:`agents.verification.report`): violating steps (``info["cost"] > 0``), split into
those
where the true state at the sample (or the requested input) breaks a constraint and those where
only the env's between-sample check caught it; breaches of ``B̂ ≥ B = ‖x‖_c − 1`` (shielded
only); the smallest slack ``B̂ − B``; the largest true ``‖x‖_c``; and the intervention rate.
Evaluation reads ``info["privileged"]``; the shield never does. A target is a vector-env
factory, a shield factory and samplers of the true parameters, so other plants plug in (see
:data:`agents.verification.targets.TARGETS`).

Outside the guarantee: the exo target also runs a time-varying true stiffness (``kh(t)
piecewise``, ``kh(t) rate-limited``: :mod:`safe_exo_env.schedules`), against the paper's
assumption of constant parameters. Those scenarios are a separate, labelled group whose
figures (violations, ``B̂ < B`` breaches) are reported but do not decide PASS or FAIL.

A user's own env (``--plant FILE.toml --env MODULE:CLASS``,
:func:`agents.verification.user.user_target`)
needs only ``info["cost"]``: without ``info["privileged"]["x"]`` the violations are counted
through it (and the actuator flag if present), while ``B̂ < B`` and ``‖x‖_c`` are reported as
"not checked" and the verdict says so.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.errors import AgentInputError
from agents.verification.defaults import NUM_ENVS, PARALLEL_STEPS, TARGET_NAMES

if TYPE_CHECKING:
    from agents.verification.batches import run_verify
    from agents.verification.policies import POLICIES, Policy
    from agents.verification.report import ArmStats, ScenarioResult, VerifyReport
    from agents.verification.runner import BREACH_TOL, Scenario, default_scenarios
    from agents.verification.targets import STARTS, TARGETS, Target

#: Where the names this module re-exports live: they are imported on first use, so that
#: ``safe-exo verify --help`` imports neither the shields nor a solver.
_REEXPORTS = {
    "BREACH_TOL": "agents.verification.runner",
    "Scenario": "agents.verification.runner",
    "default_scenarios": "agents.verification.runner",
    "POLICIES": "agents.verification.policies",
    "Policy": "agents.verification.policies",
    "STARTS": "agents.verification.targets",
    "TARGETS": "agents.verification.targets",
    "Target": "agents.verification.targets",
    "ArmStats": "agents.verification.report",
    "ScenarioResult": "agents.verification.report",
    "VerifyReport": "agents.verification.report",
    "run_verify": "agents.verification.batches",
}


def __getattr__(name: str) -> Any:
    if name in _REEXPORTS:
        return getattr(importlib.import_module(_REEXPORTS[name]), name)
    raise AttributeError(f"module 'agents.verification.verify' has no attribute {name!r}")


__all__ = [
    "BREACH_TOL",
    "NUM_ENVS",
    "PARALLEL_STEPS",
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
    p.add_argument(
        "--target", choices=sorted(TARGET_NAMES), default="exo", help="a built-in target"
    )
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
        help="run only the scenarios whose name policy/reference/plant/start[/shield] "
        "matches, e.g. 'adversary/*' or '*/band*' (the paper's backup has no /shield part)",
    )
    p.add_argument("--quick", action="store_true", help="2 episodes x 250 steps")
    own = p.add_argument_group("your own env (instead of --target)")
    own.add_argument("--plant", type=Path, metavar="FILE.toml", help="the plant the shield assumes")
    own.add_argument(
        "--env",
        metavar="MODULE:CLASS",
        help="the env class, built as CLASS(**ENV_KWARGS); MODULE is found in the current "
        "folder too, as python -m finds it",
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
        help="u = scale * action (default: the env's shield_interface(), else u_max/h for a "
        "one-entry action box [-h, h], said so; else refused: verify does not guess)",
    )
    own.add_argument(
        "--output-index",
        type=int,
        help="y = obs[index] (default: the env's shield_interface(), else 0 for a one-entry "
        "observation; else refused)",
    )
    own.add_argument("--certificate", type=Path, help="certificate file (default: synthesize)")
    p.add_argument("--out", type=Path, metavar="DIR", help="write verify.json and verify.md")
    p.add_argument(
        "--no-progress", action="store_true", help="hide the progress bar and progress lines"
    )
    p.set_defaults(handler=run_cli)
    return p


def run_cli(args: argparse.Namespace) -> int:
    """Exit status: 0 all shielded runs clean, 1 a breach, 2 the shield refused the period.

    Bad options raise :class:`AgentInputError` (``safe-exo`` prints it and exits with 2).

    :param args: the parsed ``verify`` options.
    :raises AgentInputError: for ``--plant`` without ``--env`` or the reverse.
    """
    from agents.io import check_out_dir
    from agents.verification.batches import run_verify
    from agents.verification.user import user_maps, user_target
    from shields.errors import SampledDataError
    from shields.fileio import atomic_write_text, write_json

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
        action_scale, output_index = args.action_scale, args.output_index
        maps = user_maps(
            args.plant,
            args.env,
            u_max=args.u_max,
            action_scale=action_scale,
            output_index=output_index,
            env_kwargs=env_kwargs,
        )
        if maps is not None:
            for note in maps.notes:
                print(f"safe-exo verify: {note}")
            action_scale, output_index = maps.action_scale, maps.output_index
        target = functools.partial(
            user_target,
            args.plant,
            args.env,
            dt=args.dt,
            u_max=args.u_max,
            action_scale=action_scale,
            output_index=output_index,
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
            progress=not args.no_progress,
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
