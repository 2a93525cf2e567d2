"""Fig. 5 of the paper as one four-panel matplotlib figure, from recorded traces.

(a), (b): phase plots with the ellipsoids ``Ω_pj``, their hull ``Ω_c``, the constraint lines of
``X`` and the output bound, the true state ``x`` and the vertex estimates ``x̂_i``; (c), (d): the
barrier ``B = ‖x‖_c − 1`` and its estimate ``B̂`` (35) over time, with the thresholds and the
backup intervals. The traces come from :mod:`agents.paper.experiments`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from shields.certificate import Certificate

if TYPE_CHECKING:
    from agents.paper.experiments import Trace


# -- Fig. 5 --------------------------------------------------------------------------------------
def ellipse_boundary(Q: np.ndarray, num: int = 361) -> np.ndarray:
    """Boundary of ``Ω_p = {x : xᵀ Q⁻¹ x ≤ 1}`` (15): ``L [cos θ, sin θ]`` with ``Q = L Lᵀ``.

    :param Q: a 2 × 2 positive definite shape matrix.
    :param num: the number of points.
    :return: the points, shape ``(num, 2)``.
    """
    th = np.linspace(0.0, 2.0 * np.pi, num)
    return (np.linalg.cholesky(Q) @ np.vstack([np.cos(th), np.sin(th)])).T


def hull_boundary(cert: Certificate, num: int = 721) -> np.ndarray:
    """Boundary of ``Ω_c`` (21): ``d(θ)/‖d(θ)‖_c``, directions scaled to the ellipsoids' extent.

    :param cert: a certificate of a second-order plant.
    :param num: the number of points.
    :return: the points, shape ``(num, 2)``.
    """
    th = np.linspace(0.0, 2.0 * np.pi, num)
    extent = np.sqrt(np.max([np.diag(Qj) for Qj in cert.Q], axis=0))
    d = np.vstack([np.cos(th), np.sin(th)]).T * extent
    return d / cert.norm(d)[:, None]


def backup_intervals(active: np.ndarray, t: np.ndarray) -> list[tuple[float, float]]:
    """Maximal ``[t_a, t_b)`` with the backup held over every step ``a ≤ k < b``.

    :param active: the backup flag of each step, shape ``(K,)``.
    :param t: the sample times, shape ``(K + 1,)``.
    :return: the intervals, in time order.
    """
    edges = np.diff(np.concatenate([[0], active.astype(int), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, stops, strict=True)]


_VERTEX_STYLE = (("tab:green", "--"), ("tab:purple", ":"))


def _phase(ax: Any, cert: Certificate, trace: Trace, free: Trace | None, title: str) -> None:
    for j, Qj in enumerate(cert.Q):
        e = ellipse_boundary(Qj)
        ax.plot(*e.T, color="0.5", lw=0.8, ls="--", label=r"$\Omega_{pj}$" if j == 0 else None)
    hull = hull_boundary(cert)
    ax.fill(*hull.T, color="0.93", zorder=0)
    ax.plot(*hull.T, color="k", lw=1.6, label=r"$\Omega_c$")
    x1 = np.array([-1.5, 1.5])
    for i, f in enumerate(cert.spec.F):
        for s in (1.0, -1.0):  # f x = ±1 solved for x2 (f[1] ≠ 0 on the exoskeleton)
            ax.plot(
                x1,
                (s - f[0] * x1) / f[1],
                color="tab:red",
                lw=1.0,
                ls="-.",
                label=r"$|f x| = 1$ (edge of $X$)" if (i, s) == (0, 1.0) else None,
            )
    y_lim = cert.u_max / abs(cert.k)
    for s in (1.0, -1.0):
        ax.axvline(
            s * y_lim,
            color="tab:orange",
            lw=1.0,
            ls=":",
            label=rf"$|x_1| = \bar u/|k| = {y_lim:g}$" if s > 0 else None,
        )
    if free is not None:
        ax.plot(*free.x.T, color="0.45", lw=1.0, ls=(0, (4, 2)), label=r"$x$ without shield")
    # x first and wide, the estimates on top: where they coincide both stay visible.
    ax.plot(*trace.x.T, color="tab:blue", lw=2.4, alpha=0.8, label=r"$x$ (true, $k_h = 8$)")
    ax.plot(*trace.x[0], "o", color="tab:blue", ms=4)
    for i in range(trace.x_hat.shape[1]):
        colour, ls = _VERTEX_STYLE[i % 2]
        ax.plot(
            *trace.x_hat[:, i].T,
            lw=1.0,
            ls=ls,
            color=colour,
            label=rf"$\hat x_{i + 1}$ ($k_h = {cert.plant.b[i][-1]:g}$)",
        )
    top = 1.1 * float(np.abs(hull[:, 1]).max())
    ax.set(xlim=(-1.25, 1.25), ylim=(-top, top), xlabel=r"$x_1 = y$", ylabel=r"$x_2$", title=title)
    ax.grid(alpha=0.3, lw=0.5)


def _barrier(
    ax: Any,
    cert: Certificate,
    trace: Trace,
    requested: tuple[float, float],
    used: tuple[float, float],
    shade: float = 0.2,
) -> None:
    for j, (a, b) in enumerate(backup_intervals(trace.active, trace.t)):
        ax.axvspan(
            a,
            b,
            color="tab:orange",
            alpha=shade,
            lw=0,
            label="backup $u = ky$ on" if j == 0 else None,
        )
    ax.plot(
        trace.t, cert.norm(trace.x) - 1.0, color="tab:blue", lw=1.4, label=r"$B_c = \|x\|_c - 1$"
    )
    ax.plot(trace.t, trace.b_hat, color="tab:red", lw=1.4, label=r"$\max_i \hat B_c$")
    for value, name, ls in zip(requested, (r"\bar B", r"\underline{B}"), ("--", ":"), strict=True):
        ax.axhline(value, color="k", lw=0.8, ls=ls, label=f"${name} = {value:g}$")
    for value, req in zip(used, requested, strict=True):
        if not np.isclose(value, req):  # drawn only when the sampled-data margin tightened it
            ax.axhline(value, color="0.5", lw=0.8, ls="-.", label=f"used: {value:.3g}")
    ax.grid(alpha=0.3, lw=0.5)


def plot_fig5(
    cert: Certificate,
    trace_a: Trace,
    trace_b: Trace,
    free_b: Trace | None,
    margin: Any,
    requested: tuple[float, float],
    kh: float,
) -> Any:
    """Fig. 5 as one four-panel figure: phase plots (a), (b) and barriers (c), (d).

    :param cert: the certificate both experiments ran with.
    :param trace_a: the trace of experiment (a).
    :param trace_b: the trace of experiment (b), shielded.
    :param free_b: experiment (b) without the shield (None: not drawn).
    :param margin: the shield's sampled-data margin (thresholds used, period ``h``).
    :param requested: the thresholds ``(B̄, B_)`` asked for.
    :param kh: the true human stiffness, for the title.
    :return: the matplotlib ``Figure``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 3, width_ratios=(1.0, 1.0, 1.3))
    ax_a, ax_b = fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[:, 1])
    ax_c, ax_d = fig.add_subplot(grid[0, 2]), fig.add_subplot(grid[1, 2])
    _phase(ax_a, cert, trace_a, None, r"(a) released near $\partial\Omega_c$, backup always on")
    _phase(ax_b, cert, trace_b, free_b, "(b) unsafe sinusoid, hybrid shield on")
    used = (margin.b_upper, margin.b_lower)
    for ax, trace, title in (
        (ax_c, trace_a, "(c) experiment (a)"),
        (ax_d, trace_b, "(d) experiment (b)"),
    ):
        _barrier(ax, cert, trace, requested, used)
        ax.set(
            xlim=(trace.t[0], trace.t[-1]),
            ylim=(-1.05, 0.1),
            xlabel="$t$ (s)",
            ylabel="$B$",
            title=title,
        )
    # The thresholds sit 0.01 apart near 0: a zoom shows the switching between them.
    zoom = ax_d.inset_axes((0.15, 0.13, 0.23, 0.46))
    _barrier(zoom, cert, trace_b, requested, used, shade=0.45)
    zoom.set(xlim=(4.4, 5.4), ylim=(-0.125, 0.005))
    zoom.tick_params(labelsize=6)
    ax_d.indicate_inset_zoom(zoom, edgecolor="0.3")
    handles, labels = ax_b.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower left", ncols=4, fontsize=8, frameon=False)
    handles, labels = ax_d.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower right", ncols=3, fontsize=8, frameon=False)
    fig.suptitle(
        rf"Fig. 5 reproduced ($k = {cert.k:g}$, $\alpha_0 = {cert.alpha0:g}$, "
        rf"$\alpha = {cert.alpha:.2f}$, true $k_h = {kh:g}$, $h = {margin.h:g}$ s): "
        r"$\max_i \hat B_c \geq B_c$ throughout",
        fontsize=10,
    )
    return fig
