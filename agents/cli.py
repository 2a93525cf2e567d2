"""The ``safe-exo`` console script.

Each subcommand is a small ``_add_<name>(subparsers)`` function that registers its parser and
sets ``handler``; the handler imports its implementation lazily, so a fast command such as
``safe-exo synthesize`` never pays for torch or stable-baselines3. To add a subcommand, write
its ``_add_<name>`` and append it to :data:`SUBCOMMANDS`.

Errors of the :mod:`shields` package (and unreadable files) are printed as
``safe-exo: error: <message>`` on stderr with exit status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from shields.errors import ShieldError

Handler = Callable[[argparse.Namespace], int]


# -- synthesize ----------------------------------------------------------------------------------
def _add_synthesize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synthesize",
        help="solve the LMIs (33)-(34) for a plant and print/save the certificate",
        description="Synthesize the ellipsoids (33) and the estimator (34) of a certificate.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--preset", choices=["paper"], help="a built-in problem (Section V)")
    src.add_argument(
        "--plant", type=Path, metavar="FILE.toml", help="a plant file (see shields.problem)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead")
    p.add_argument("--out", type=Path, metavar="FILE", help="write the certificate file")
    p.set_defaults(handler=_run_synthesize)


def _certificate_summary(cert: Any, seconds: float) -> dict[str, Any]:
    return {
        "alpha": cert.alpha,
        "alpha0": cert.alpha0,
        "a_hat": cert.a_hat.tolist(),
        "A0": cert.A0.tolist(),
        "Q": [Q.tolist() for Q in cert.Q],
        "rho": list(cert.rho),
        "directions": cert.directions.tolist(),
        "k": cert.k,
        "u_max": cert.u_max,
        "plant": cert.plant.to_dict(),
        "spec": cert.spec.to_dict(),
        "solve_seconds": seconds,
    }


def _fmt(values: Any) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def _print_text(cert: Any, seconds: float, reference: dict[str, Any] | None) -> None:
    print(f"plant '{cert.plant.name}': order {cert.n}, {cert.plant.n_vertices} vertices")
    print(f"backup u = k y with k = {cert.k:g}, ū = {cert.u_max:g}, α0 = {cert.alpha0:g}")
    print("ellipsoids (33):")
    for j, (x, rho, Q) in enumerate(zip(cert.directions, cert.rho, cert.Q, strict=True)):
        print(f"  x_{j} = {_fmt(x)}   ρ_{j} = {rho:.6g}")
        for row in Q:
            print(f"    Q_{j} | {_fmt(row)}")
    print("estimator (34):")
    a_paper = alpha_paper = ""
    if reference is not None:
        a_paper = f"   (paper: {_fmt(reference['a_hat'])})"
        alpha_paper = f"   (paper: {reference['alpha']:.2f})"
    print(f"  â = {_fmt(cert.a_hat)}{a_paper}")
    print(f"  α = {cert.alpha:.6g}{alpha_paper}")
    print(f"solved and verified in {seconds:.3g} s")


def _run_synthesize(args: argparse.Namespace) -> int:
    import time

    from safe_exo_env import exo
    from shields import problem as problems
    from shields.synthesis import synthesize

    if args.preset == "paper":
        prob = exo.paper_problem()
        reference = {"a_hat": list(exo.PAPER_A_HAT), "alpha": exo.PAPER_ALPHA}
    else:
        prob = problems.load_problem(args.plant)
        reference = None
    t0 = time.perf_counter()
    cert = synthesize(prob)
    seconds = time.perf_counter() - t0
    if args.json:
        summary = _certificate_summary(cert, seconds)
        if reference is not None:
            summary["paper"] = reference
        print(json.dumps(summary))
    else:
        _print_text(cert, seconds, reference)
    if args.out is not None:
        path = cert.save(args.out)
        print(f"wrote certificate to {path}", file=sys.stderr if args.json else sys.stdout)
    return 0


# -- entry point ---------------------------------------------------------------------------------
def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    from agents.reproduce import add_reproduce_parser

    add_reproduce_parser(sub)


def _add_verify(sub: argparse._SubParsersAction) -> None:
    from agents.verify import add_verify_parser

    add_verify_parser(sub)


def _add_train(sub: argparse._SubParsersAction) -> None:
    from agents.train import add_train_parser

    add_train_parser(sub)


def _add_compare(sub: argparse._SubParsersAction) -> None:
    from agents.compare import add_compare_parser

    add_compare_parser(sub)


def _add_bench(sub: argparse._SubParsersAction) -> None:
    from benchmarks.suite import add_bench_parser

    add_bench_parser(sub)


SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_synthesize,
    _add_reproduce,
    _add_train,
    _add_compare,
    _add_verify,
    _add_bench,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="safe-exo",
        description="Estimator-based barrier shields for a human-exoskeleton benchmark.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``safe-exo``; returns the exit status (argparse usage errors exit with 2)."""
    args = build_parser().parse_args(argv)
    handler: Handler = getattr(args, "handler", None) or args.func
    try:
        return handler(args)
    except (ShieldError, OSError) as exc:
        print(f"safe-exo: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
