"""Narrowing the barrier bound (35) by the measured output: the slab of the vertices' hull.

With ``r_k = e^{−αt} ε̄0 + d_k``, the argument of :mod:`shields.estimator` reads
``x = Σ_i λ_i x̂_i + η`` with ``‖η‖_c ≤ r_k``, where ``λ`` are the convex coordinates of the
true coefficients among the vertices (``x̂`` and the hold error are affine in them). The
output is measured: ``c0 x = y`` and ``|y_meas − y| ≤ ε_y``. So
``|c0 Σ λ_i x̂_i − y_meas| ≤ ρ r_k + ε_y = w_k``, with ``ρ = max_{‖η‖_c ≤ 1} |c0 η|``, and

    B ≤ max{‖z‖_c : z ∈ P} + r_k − 1,    P = conv{x̂_i} ∩ {z : |c0 z − y_meas| ≤ w_k},

which never exceeds (35), since ``P`` lies in the hull. A convex norm takes its maximum over
the polytope ``P`` at a vertex of ``P``, and every vertex of ``P`` is an end of the part of
some edge ``[x̂_i, x̂_j]`` inside the slab. On the exoskeleton (two vertices, ``P`` one
segment) this cuts the slack ``B̂ − B`` near the boundary of ``Ω_c`` from about 0.06 to under
0.01. If the slab misses the hull, the measurements contradict the model (the coefficients
moved, say) and the bound falls back to (35).

The batched rule is :func:`slab_points`, used by :class:`shields.estimator.BatchEstimator`;
:func:`edge_ends` is the same rule on one env's floats, used by
:class:`shields.logic.SingleShieldCore` (``tests/shields/test_slab.py`` checks both against a
sampled oracle and each other).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shields.certificate import Certificate

#: ``output_slab=None`` narrows the hull by the output for plants with at most this many vertices.
SLAB_AUTO_VERTICES = 3
# Added to the slab's half-width: covers the rounding of c0 x̂_i (~1e-16 |x̂|) many times over.
_SLAB_SLACK = 1e-9


def vertex_pairs(n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """The edges ``(i, j)``, ``i < j``, of the simplex over ``n_vertices`` vertices.

    :param n_vertices: the plant's vertex count (at least 2 for an edge).
    :return: the arrays ``i`` and ``j``.
    """
    i, j = np.triu_indices(n_vertices, k=1)
    return i.astype(np.intp), j.astype(np.intp)


def slab_points(
    xhat: np.ndarray, s: np.ndarray, lo: np.ndarray, hi: np.ndarray, pairs: tuple
) -> tuple[np.ndarray, np.ndarray]:
    """The ends of each edge's part inside the slab ``lo ≤ c0 z ≤ hi`` (module docstring).

    Over a leading batch axis. Every vertex of the slice ``conv{x̂_i} ∩ slab`` is one of the
    valid points, so the largest norm over them is the largest over the slice. An edge of
    constant output inside the slab is kept whole.

    :param xhat: vertex estimates ``(N, n_v, n)``.
    :param s: their outputs ``c0 x̂_i``, ``(N, n_v)``.
    :param lo: the slab's lower ends, ``(N,)``.
    :param hi: its upper ends, ``(N,)``.
    :param pairs: the edges, from :func:`vertex_pairs`.
    :return: the points ``(N, 2·n_edges, n)`` (both ends of every edge, clipped to it) and
        whether each lies on its edge's part inside the slab, ``(N, 2·n_edges)``.
    """
    i, j = pairs
    n_edges = len(i)
    si = s[:, i]
    d = s[:, j] - si
    flat = d == 0.0
    some_flat = bool(flat.any())  # rare (θ = 0 at a reset): fixed up below, off the hot path
    if some_flat:
        d = np.where(flat, 1.0, d)
    t_lo = (lo[:, None] - si) / d
    t_hi = (hi[:, None] - si) / d
    t = np.concatenate([np.minimum(t_lo, t_hi), np.maximum(t_lo, t_hi)], axis=1)
    valid = (t[:, n_edges:] >= 0.0) & (t[:, :n_edges] <= 1.0)
    np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
    if some_flat:
        valid = np.where(flat, (lo[:, None] <= si) & (si <= hi[:, None]), valid)
        t[:, :n_edges][flat] = 0.0
        t[:, n_edges:][flat] = 1.0
    ends_i, ends_j = np.concatenate([i, i]), np.concatenate([j, j])
    xi = xhat[:, ends_i]
    points = xhat[:, ends_j] - xi
    points *= t[..., None]
    points += xi
    return points, np.concatenate([valid, valid], axis=1)


@dataclass(frozen=True)
class SlabModel:
    """What narrowing the hull by the measured output needs, precomputed.

    :param pairs: the simplex's edges (:func:`vertex_pairs`).
    :param c0: the output row, ``y = c0 x``.
    :param rho: ``max_{‖η‖_c ≤ 1} |c0 η|``, the output's reach on the unit set.
    :param width_offset: ``ε_y`` plus :data:`_SLAB_SLACK` (the slab's half-width beyond
        ``ρ r_k``).
    :param edges: ``pairs`` as ``(i, j)`` tuples of ints, for one env's float path.
    """

    pairs: tuple[np.ndarray, np.ndarray]
    c0: np.ndarray
    rho: float
    width_offset: float
    edges: list[tuple[int, int]]

    @classmethod
    def build(cls, cert: Certificate, output_error: float) -> SlabModel:
        """For a certificate's plant and norm.

        :param cert: the certificate (its plant's vertices and ``c0``, its norm).
        :param output_error: ``ε_y``, the bound on the error of the measured output.
        """
        c0 = np.asarray(cert.plant.c0, dtype=float)
        rho = float(cert.composite.dual(c0))
        pairs = vertex_pairs(cert.plant.n_vertices)
        edges = list(zip(pairs[0].tolist(), pairs[1].tolist(), strict=True))
        offset = float(output_error) + _SLAB_SLACK
        return cls(pairs=pairs, c0=c0, rho=rho, width_offset=offset, edges=edges)

    @property
    def n_points(self) -> int:
        """Candidate points per env: both ends of every edge."""
        return 2 * len(self.pairs[0])


def edge_ends(
    s: list[float], lo: float, hi: float, edges: list[tuple[int, int]]
) -> tuple[list[float], list[float], list[int], list[int]]:
    """:func:`slab_points` for one env, on Python floats: the valid edges only.

    :param s: the vertex outputs ``c0 x̂_i``.
    :param lo: the slab's lower end.
    :param hi: its upper end.
    :param edges: the edges ``(i, j)``.
    :return: for each edge that meets the slab, the start and stop of its part inside (as
        fractions of the edge), and its ends ``i`` and ``j``.
    """
    starts, stops, first, second = [], [], [], []
    for i, j in edges:
        d = s[j] - s[i]
        if d == 0.0:
            if not lo <= s[i] <= hi:
                continue
            start, stop = 0.0, 1.0
        else:
            t_lo, t_hi = (lo - s[i]) / d, (hi - s[i]) / d
            start, stop = min(t_lo, t_hi), max(t_lo, t_hi)
            if stop < 0.0 or start > 1.0:
                continue
            start, stop = min(max(start, 0.0), 1.0), min(max(stop, 0.0), 1.0)
        starts.append(start)
        stops.append(stop)
        first.append(i)
        second.append(j)
    return starts, stops, first, second


def largest_on_slab(
    xhat: np.ndarray, y: float, radius: float, slab: SlabModel, norm: Any
) -> float | None:
    """The largest norm over the slice for one env (:func:`edge_ends`, then the norms of the
    ends); None when the slab misses the hull (where (35) applies as it is) or holds all of
    it (where (35) is the same number, and cheaper).

    :param xhat: the vertex estimates ``(n_v, n)``.
    :param y: the measured output.
    :param radius: ``r_k``, the bound on the estimate's error.
    :param slab: the precomputed slab model.
    :param norm: the composite norm (:class:`shields.norms.CompositeNorm`).
    """
    s = (xhat @ slab.c0).tolist()
    w = slab.rho * radius + slab.width_offset
    lo, hi = y - w, y + w
    if lo <= min(s) and max(s) <= hi:  # the slab holds the whole hull: (35) is the answer
        return None
    X = xhat.tolist()
    starts, stops, first, second = edge_ends(s, lo, hi, slab.edges)
    if not first:
        return None
    # Python floats: a few rows cost less this way than through numpy's per-call overhead.
    return max(
        norm.row([a + t * (b - a) for a, b in zip(X[i], X[j], strict=False)])
        for i, j, t in zip(first + first, second + second, starts + stops, strict=False)
    )
