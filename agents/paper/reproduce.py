"""``safe-exo reproduce``: the paper's Section V (synthesis figures and Fig. 5) from this project.

Everything is drawn from the project's own pieces: the certificate of :func:`shields.synthesize`
for :func:`safe_exo_env.exo.paper_problem`, the ``SafeExo-v0`` env (its exact sampled-data
dynamics, the paper's reference) and :class:`shields.BarrierShield` with its own estimator, run
by :mod:`agents.paper.experiments`.

Experiments (Section V.B): (a) release near ``∂Ω_c`` with ``ẏ = 0``, zero nominal input, backup
``u = k y`` always on, 0-4 s; (b) start at the origin, a nominal tracker of the unsafe
reference ``1.2 sin(0.05·2π t)`` behind the hybrid shield (``B̄ = −0.01``, ``B_ = −0.02``),
0-20 s. Outputs in ``--out``: ``fig5.png``, ``fig5.pdf``, ``reproduce.json`` (figures and
per-experiment summaries) and ``traces.npz`` (the recorded signals), all written atomically.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the command's imports are in its functions, so that --help starts fast
    from agents.paper.experiments import Trace
    from shields.certificate import Certificate

#: Release point of experiment (a): ``RELEASE_LEVEL · d/‖d‖_c`` along ``d = RELEASE_DIRECTION``
#: (the paper's second ellipsoid direction: ``ẏ = −12 x1 + x2 = 0``, a force held near its limit).
RELEASE_DIRECTION = (1.0, 12.0)
RELEASE_LEVEL = 0.99
#: The paper's thresholds of experiment (b).
PAPER_B_UPPER = -0.01
#: The paper's initial-error bound ``ε̄0`` ("the system starts inside Ω_c") in both experiments.
PAPER_EPS0 = 1.0
PAPER_B_LOWER = -0.02
#: Slack on α when checking that the paper's ``â`` is feasible for our ``Q_j`` in (34).
FEASIBILITY_SLACK = 1e-3


def paper_figures(cert: Certificate) -> dict[str, Any]:
    """Our synthesis figures beside the paper's, and whether the paper's ``â`` is feasible (34).

    The optimum of (34) is flat along a curve of ``â``, so our ``â`` may differ; the paper's is
    checked at our ``Q_j``: ``λ_max(A0(â_p) Q_j + Q_j A0(â_p)ᵀ + 2 (α − slack) Q_j) ≤ 0``.

    :param cert: our certificate for the paper's problem.
    :return: ``ours``, ``paper`` and ``paper_a_hat_check``.
    """
    import numpy as np

    from safe_exo_env.exo import PAPER_A_HAT, PAPER_ALPHA, PAPER_ALPHA0
    from shields.lmi import decay_lmi, decay_rate
    from shields.plant import canonical_form

    a_paper = np.array(PAPER_A_HAT)
    A0p = canonical_form(a_paper, np.zeros_like(a_paper))[0]
    eigs = [decay_lmi(A0p, Qj, cert.alpha - FEASIBILITY_SLACK)[0] for Qj in cert.Q]
    return {
        "ours": {
            "rho": list(cert.rho),
            "a_hat": cert.a_hat.tolist(),
            "alpha": cert.alpha,
            "alpha0": cert.alpha0,
            "Q": [Qj.tolist() for Qj in cert.Q],
            "directions": cert.directions.tolist(),
            "k": cert.k,
        },
        "paper": {
            "rho": None,
            "a_hat": list(PAPER_A_HAT),
            "alpha": PAPER_ALPHA,
            "alpha0": PAPER_ALPHA0,
        },
        "paper_a_hat_check": {
            "slack": FEASIBILITY_SLACK,
            "max_eig": eigs,
            "feasible": bool(max(eigs) <= 0.0),
            "decay_rate": decay_rate(A0p, cert.Q),
        },
    }


def _print_figures(fig: dict[str, Any], margin: Any) -> None:
    ours, paper, chk = fig["ours"], fig["paper"], fig["paper_a_hat_check"]
    rows = [(f"ρ_{j + 1}", f"{r:.4f}", "n/a") for j, r in enumerate(ours["rho"])]
    rows += [
        (f"â{i + 1}", f"{a:.4f}", f"{p:.2f}")
        for i, (a, p) in enumerate(zip(ours["a_hat"], paper["a_hat"], strict=True))
    ]
    rows += [("α", f"{ours['alpha']:.4f}", f"{paper['alpha']:.2f}")]
    rows += [("α0", f"{ours['alpha0']:.4f}", f"{paper['alpha0']:.2f}")]
    print("synthesis (33)-(34) for the paper's exoskeleton (Section V):")
    print(f"  {'':4s} {'ours':>10s} {'paper':>8s}")
    for name, a, b in rows:
        print(f"  {name:4s} {a:>10s} {b:>8s}")
    eig = ", ".join(f"{e:.4g}" for e in chk["max_eig"])
    verdict = "feasible" if chk["feasible"] else "NOT feasible"
    print(
        f"  paper's â = ({paper['a_hat'][0]:.2f}, {paper['a_hat'][1]:.2f}) at our Q_j: "
        f"λ_max(A0 Q_j + Q_j A0ᵀ + 2(α − {chk['slack']:g}) Q_j) = [{eig}] -> {verdict} "
        f"(its rate: {chk['decay_rate']:.4f})"
    )
    print(
        f"  sampled-data margin at dt = {margin.h:g} s: rise m = {margin.rise:.4g} per period; "
        f"thresholds used B̄ = {margin.b_upper:.4g}, B_ = {margin.b_lower:.4g} "
        f"(requested {PAPER_B_UPPER:g}, {PAPER_B_LOWER:g})"
    )


def _save_traces(path: Path, traces: dict[str, Trace]) -> Path:
    import numpy as np

    from shields.fileio import atomic_write_bytes

    arrays = {
        f"{name}_{field}": getattr(tr, field)
        for name, tr in traces.items()
        for field in ("t", "x", "x_hat", "b_hat", "ref", "active", "cost")
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def reproduce(out: Path) -> dict[str, Any]:
    """Run the synthesis and both experiments, write the figure and JSON to ``out``.

    :param out: the output directory (created if missing).
    :return: the contents of ``reproduce.json``.
    """
    import numpy as np

    from agents.io import save_figure
    from agents.paper.experiments import (
        PAPER_KH,
        SineTracker,
        run_experiment,
        trace_summary,
        zero_policy,
    )
    from agents.paper.fig5 import plot_fig5
    from safe_exo_env.exo import paper_problem
    from shields import synthesize
    from shields.fileio import write_json

    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cert = synthesize(paper_problem())
    d = np.array(RELEASE_DIRECTION)
    x0_a = RELEASE_LEVEL * d / float(cert.norm(d[None, :])[0])
    # The paper's bound (35) as it is: "the system starts safe", ε̄0 = 1 (the env would allow
    # 0 from rest), and no narrowing by the measured output.
    paper_start = {"eps0_bound": PAPER_EPS0, "output_slab": False}
    trace_a, _ = run_experiment(
        cert,
        x0=x0_a,
        seconds=4.0,
        policy=zero_policy,
        shield_kwargs={"always_backup": True, **paper_start},
    )
    tracker = SineTracker(u_max=cert.u_max)
    thresholds = {"b_upper": PAPER_B_UPPER, "b_lower": PAPER_B_LOWER, **paper_start}
    trace_b, shield_b = run_experiment(
        cert, x0=np.zeros(cert.n), seconds=20.0, policy=tracker, shield_kwargs=thresholds
    )
    trace_free, _ = run_experiment(None, x0=np.zeros(cert.n), seconds=20.0, policy=tracker)
    margin = shield_b.core.margin
    figures = paper_figures(cert)
    _print_figures(figures, margin)
    traces = {"a": trace_a, "b": trace_b, "b_unshielded": trace_free}
    fig = plot_fig5(
        cert, trace_a, trace_b, trace_free, margin, (PAPER_B_UPPER, PAPER_B_LOWER), PAPER_KH
    )
    png = save_figure(fig, out / "fig5.png", dpi=200)
    pdf = save_figure(fig, out / "fig5.pdf")
    npz = _save_traces(out / "traces.npz", traces)
    summary_a, summary_b = trace_summary(trace_a, cert), trace_summary(trace_b, cert)
    result = {
        "figures": figures,
        "margin": {
            "dt": margin.h,
            "rise": margin.rise,
            "backup_rate": margin.backup_rate,
            "b_upper_requested": PAPER_B_UPPER,
            "b_lower_requested": PAPER_B_LOWER,
            "b_upper_used": margin.b_upper,
            "b_lower_used": margin.b_lower,
        },
        "experiments": {
            "a": {
                "description": "release near ∂Ω_c, zero nominal input, backup always on",
                "x0": x0_a.tolist(),
                "kh": PAPER_KH,
                **summary_a,
            },
            "b": {
                "description": "unsafe reference 1.2 sin(0.05·2π t), hybrid shield",
                "x0": [0.0] * cert.n,
                "kh": PAPER_KH,
                "b_upper": PAPER_B_UPPER,
                "b_lower": PAPER_B_LOWER,
                "tracker_kp": tracker.kp,
                "unshielded_max_abs_y": float(np.abs(trace_free.x[:, 0]).max()),
                "unshielded_cost_total": float(trace_free.cost.sum()),
                **summary_b,
            },
        },
        "files": {"png": png.name, "pdf": pdf.name, "traces": npz.name},
    }
    for name, s in (("a", summary_a), ("b", summary_b)):
        print(
            f"experiment ({name}): min(B̂ − B) = {s['min_gap_b_hat_minus_b']:.4g}, "
            f"max|y| = {s['max_abs_y']:.4f}, max‖x‖_c = {s['max_norm_c']:.4f}, "
            f"‖x‖_c {s['initial_norm_c']:.3f} -> {s['final_norm_c']:.3f}, "
            f"backup {100 * s['backup_fraction']:.1f}% of the time, cost {s['cost_total']:g}"
        )
    print(
        f"  (b) without the shield the same tracker reaches max|y| = "
        f"{result['experiments']['b']['unshielded_max_abs_y']:.4f}"
    )
    result["wall_seconds"] = time.perf_counter() - start
    path = write_json(out / "reproduce.json", result)
    print(f"wrote {png}, {pdf}, {npz}, {path} in {result['wall_seconds']:.1f} s")
    return result


def _run_reproduce(args: argparse.Namespace) -> int:
    from agents.io import check_out_dir

    reproduce(check_out_dir(args.out))
    return 0


def add_reproduce_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``safe-exo reproduce [--out DIR]``.

    :param subparsers: the ``add_subparsers()`` object of the ``safe-exo`` parser.
    :return: the subcommand's parser (its ``handler`` returns the exit status).
    """
    p = subparsers.add_parser(
        "reproduce",
        help="reproduce the paper's synthesis figures and Fig. 5",
        description="Print the synthesis figures beside the paper's and regenerate Fig. 5 "
        "(PNG and PDF) with the project's own env, estimator and shield. Writes fig5.png, "
        "fig5.pdf, reproduce.json (the figures and each experiment's summary) and traces.npz "
        "(every recorded signal, to replot: arrays <run>_<signal> for the runs a, b and "
        "b_unshielded and the signals t, x, x_hat, b_hat, ref, active, cost).",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/reproduce"),
        metavar="DIR",
        help="output directory (default: runs/reproduce)",
    )
    p.set_defaults(handler=_run_reproduce)
    return p
