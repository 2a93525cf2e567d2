"""``safe-exo synthesize``: solve the LMIs (33)-(34) for a plant and print or save the
certificate.

Ellipsoids are numbered from 1 in the printed text (``x_1``, ``ρ_1``, ``Q_1``), as in the paper
and ``safe-exo reproduce``. A plant file without directions or ``alpha0`` gets the documented
defaults (:func:`shields.problem.suggest_directions`, :data:`shields.problem.DEFAULT_ALPHA0`),
and a note on stderr says so. ``--out`` is checked before any work. It imports neither torch
nor stable-baselines3, so it starts fast.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.errors import AgentInputError

if TYPE_CHECKING:  # imported by the command, so that --help starts fast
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
    for j, (x, rho, Q) in enumerate(zip(cert.directions, cert.rho, cert.Q, strict=True), 1):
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
        description=(
            "Synthesize the ellipsoids (33) and the estimator (34) of a certificate, for the "
            "paper's exoskeleton or for a plant file (its format, and how to choose k, alpha0 "
            "and the directions, are in the plant file guide under docs). Ellipsoids are numbered "
            "from 1. A plant file without directions or alpha0 gets the documented defaults, "
            "announced on stderr."
        ),
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--preset",
        choices=["paper"],
        help="a built-in problem: 'paper' is Section V (default: none; give this or --plant)",
    )
    src.add_argument(
        "--plant",
        type=Path,
        metavar="FILE.toml",
        help="a plant file, format in docs/plant-file.md; `safe-exo check-plant FILE` explains "
        "one (default: none; give this or --preset)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object instead of the text report (default: off)",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="FILE",
        help="also write the certificate to this file, replacing an existing file atomically; "
        "missing folders are created (default: none, nothing is written)",
    )
    p.set_defaults(handler=_run_synthesize)
    return p


def check_out(path: Path) -> None:
    """Refuse a certificate destination that cannot be written, before any work.

    :param path: the ``--out`` value.
    :raises AgentInputError: ``path`` is a directory, lies under a file, or its nearest
        existing folder is not writable.
    """
    if path.is_dir():
        raise AgentInputError(
            f"--out {path} is a directory; give a file name, e.g. --out {path / 'cert.json'}"
        )
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise AgentInputError(f"--out {path} cannot be written: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise AgentInputError(f"--out {path} cannot be written: folder {parent} is not writable")


def _notes(defaults: tuple[str, ...], prob: Any) -> list[str]:
    """What a plant file left to the defaults, in one line each."""
    notes = []
    if "synthesis.alpha0" in defaults:
        notes.append(f"[synthesis] alpha0 not given: using the default α0 = {prob.alpha0:g}")
    if "synthesis.directions" in defaults:
        rows = ", ".join(_fmt(d) for d in prob.directions)
        notes.append(
            f"[synthesis] directions not given: using the suggested directions = [{rows}] "
            "(the output axis, and the plant at rest at y = 1 where that differs; see "
            "docs/plant-file.md)"
        )
    return notes


def _run_synthesize(args: argparse.Namespace) -> int:
    from shields import problem as problems
    from shields.synthesis import synthesize

    if args.out is not None:
        check_out(args.out)
    if args.preset == "paper":
        from safe_exo_env import exo

        prob = exo.paper_problem()
        reference = {"a_hat": list(exo.PAPER_A_HAT), "alpha": exo.PAPER_ALPHA}
    else:
        plant_file = problems.read_plant_file(args.plant)
        prob = plant_file.problem
        reference = None
        for note in _notes(plant_file.defaults, prob):
            print(f"safe-exo: note: {note}", file=sys.stderr)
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
        replaced = args.out.exists()
        path = cert.save(args.out)
        how = " (replaced the previous file)" if replaced else ""
        print(f"wrote certificate to {path}{how}", file=sys.stderr if args.json else sys.stdout)
    return 0
