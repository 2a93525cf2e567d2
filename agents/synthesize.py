"""``safe-exo synthesize``: solve the LMIs (33)-(34) for a plant and print or save the
certificate.

It imports neither torch nor stable-baselines3, so it starts fast.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from shields.certificate import Certificate


def certificate_summary(cert: Certificate, seconds: float) -> dict[str, Any]:
    """The ``--json`` output: the certificate's figures, its plant and spec, the solve time.

    :param cert: the synthesised certificate.
    :param seconds: the wall time of the synthesis.
    :return: plain JSON data with ``alpha``, ``alpha0``, ``a_hat``, ``A0``, ``Q``, ``rho``,
        ``directions``, ``k``, ``u_max``, ``plant``, ``spec`` and ``solve_seconds``.
    """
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


def _print_text(cert: Certificate, seconds: float, reference: dict[str, Any] | None) -> None:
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


def add_synthesize_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``safe-exo synthesize --preset paper | --plant FILE.toml [--json] [--out]``.

    :param subparsers: the ``add_subparsers()`` object of the ``safe-exo`` parser.
    :return: the subcommand's parser (its ``handler`` returns the exit status).
    """
    p = subparsers.add_parser(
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
    return p


def _run_synthesize(args: argparse.Namespace) -> int:
    from shields import problem as problems
    from shields.synthesis import synthesize

    if args.preset == "paper":
        prob = problems.paper_problem()
        reference = {"a_hat": list(problems.PAPER_A_HAT), "alpha": problems.PAPER_ALPHA}
    else:
        prob = problems.load_problem(args.plant)
        reference = None
    t0 = time.perf_counter()
    cert = synthesize(prob)
    seconds = time.perf_counter() - t0
    if args.json:
        summary = certificate_summary(cert, seconds)
        if reference is not None:
            summary["paper"] = reference
        print(json.dumps(summary))
    else:
        _print_text(cert, seconds, reference)
    if args.out is not None:
        path = cert.save(args.out)
        print(f"wrote certificate to {path}", file=sys.stderr if args.json else sys.stdout)
    return 0
