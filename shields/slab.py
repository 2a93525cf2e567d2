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
moved, say) and the bound falls back to (35); :func:`meets_hull` is that test on its own,
per env, for the consistency monitor (:mod:`shields.monitor`).

The rule is :func:`slab_cut` and :func:`along`, in lane arithmetic (:mod:`shields.lanes`):
:func:`slab_max` runs it over a batch and :func:`largest_on_slab` on one env's floats, both
for :class:`shields.estimator.Estimator`
(``tests/shields/test_slab.py`` checks it against a linear-programming oracle, and both uses
against each other).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shields.certificate import Certificate
from shields.errors import InvalidStateError
from shields.lane_algebra import dot
from shields.lane_constants import UNIT, in_kinds
from shields.lanes import Lane, all_finite, maximum, minimum, where

#: ``output_slab=None`` narrows the hull by the output for plants with at most this many vertices.
SLAB_AUTO_VERTICES = 3
# Added to the slab's half-width: covers the rounding of c0 x̂_i (~1e-16 |x̂|) many times over.
_SLAB_SLACK = 1e-9
_NO_EDGE = in_kinds(-math.inf)[1]  # slab_max's value where no edge meets the slab


def vertex_pairs(n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """The edges ``(i, j)``, ``i < j``, of the simplex over ``n_vertices`` vertices.

    :param n_vertices: the plant's vertex count (at least 2 for an edge).
    :return: the arrays ``i`` and ``j``.
    """
    i, j = np.triu_indices(n_vertices, k=1)
    return i.astype(np.intp), j.astype(np.intp)


def slab_cut(si: Lane, sj: Lane, lo: Lane, hi: Lane) -> tuple[Lane, Lane, Lane]:
    """Where the edge ``[x̂_i, x̂_j]`` meets the slab ``lo ≤ c0 z ≤ hi``: lane arithmetic
    (:mod:`shields.lanes`), so one env's floats and a batch's arrays run the same rule.

    The edge's outputs run from ``s_i`` to ``s_j``; their part inside the slab is
    ``[max(lo, min(s_i, s_j)), min(hi, max(s_i, s_j))]``, and its ends lie at the fractions
    ``t = (v − s_i) / (s_j − s_i)`` of the edge. An edge of constant output inside the slab is
    kept whole (``t = 0`` and ``1``). The fractions lie in ``[0, 1]`` without clipping:
    subtraction and division round monotonically, so ``v`` between ``s_i`` and ``s_j`` gives
    ``t`` between 0 and 1 (and ``v = s_j`` gives exactly 1); an edge that misses the slab gets
    the fractions of its nearer end, so that its (discarded) points stay on the edge.

    :param si: the output ``c0 x̂_i`` of the edge's first end.
    :param sj: the output of its second end.
    :param lo: the slab's lower end.
    :param hi: its upper end.
    :return: whether the edge meets the slab, and the fractions of its part's two ends.
    """
    zero, one, _ = UNIT[si.__class__ is np.ndarray]
    d = sj - si
    flat = d == zero
    step = where(flat, one, d)
    s_min, s_max = minimum(si, sj), maximum(si, sj)
    low, high = maximum(lo, s_min), minimum(hi, s_max)
    valid = low <= high
    # only where the edge misses the slab do these move low and high (back onto the edge)
    low, high = minimum(low, s_max), maximum(high, s_min)
    return valid, (low - si) / step, where(flat, one, (high - si) / step)


def along(a: Lane, b: Lane, t: Lane) -> Lane:
    """The point ``a + t (b − a)`` at the fraction ``t`` of the edge ``[a, b]``, elementwise: one
    coordinate in floats, or whole arrays of coordinates that broadcast.

    :param a: the edge's first end.
    :param b: its second end.
    :param t: the fraction.
    """
    return a + t * (b - a)


@dataclass(frozen=True)
class SlabModel:
    """What narrowing the hull by the measured output needs, precomputed.

    :param c0_list: the output row ``c0`` (``y = c0 x``) as Python floats, for lane products.
    :param rho: ``max_{‖η‖_c ≤ 1} |c0 η|``, the output's reach on the unit set.
    :param width_offset: ``ε_y`` plus :data:`_SLAB_SLACK` (the slab's half-width beyond
        ``ρ r_k``).
    :param edges: the simplex's edges (:func:`vertex_pairs`) as ``(i, j)`` tuples of ints.
    :param ends: the vertices ``i`` of every edge, then its ``j``: the rows :func:`slab_max`
        reads; None when that is every vertex in order (two vertices, one edge).
    """

    c0_list: list[float]
    rho: float
    width_offset: float
    edges: list[tuple[int, int]]
    ends: np.ndarray | None
    #: ``(c0_list, rho, width_offset)`` in both lane kinds (:mod:`shields.lane_constants`).
    numbers: tuple[Any, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        numbers = in_kinds((self.c0_list, self.rho, self.width_offset))
        object.__setattr__(self, "numbers", numbers)  # derived once: the class is frozen

    @classmethod
    def build(cls, cert: Certificate, output_error: float) -> SlabModel:
        """For a certificate's plant and norm.

        :param cert: the certificate (its plant's vertices and ``c0``, its norm).
        :param output_error: ``ε_y``, the bound on the error of the measured output.
        """
        c0 = np.asarray(cert.plant.c0, dtype=float)
        rho = float(cert.composite.dual(c0))
        offset = float(output_error) + _SLAB_SLACK
        return cls.for_vertices(cert.plant.n_vertices, c0, rho, offset)

    @classmethod
    def for_vertices(
        cls, n_vertices: int, c0: np.ndarray, rho: float, width_offset: float
    ) -> SlabModel:
        """From its numbers: the edges and their ends of the simplex over ``n_vertices``.

        :param n_vertices: the plant's vertex count (at least 2).
        :param c0: the output row.
        :param rho: the output's reach on the unit set.
        :param width_offset: the slab's half-width beyond ``ρ r_k``.
        """
        pairs = vertex_pairs(n_vertices)
        edges = list(zip(pairs[0].tolist(), pairs[1].tolist(), strict=True))
        ends = np.concatenate(pairs)
        same = np.array_equal(ends, np.arange(n_vertices))
        c0_list = np.asarray(c0, dtype=float).tolist()
        return cls(c0_list, float(rho), float(width_offset), edges, None if same else ends)

    def half_width(self, radius: Lane) -> Lane:
        """``w = ρ r + ε_y`` (plus the rounding slack): the slab's half-width for an error
        bound ``r`` on the estimates.

        :param radius: ``r``, a float or an array.
        """
        _, rho, offset = self.numbers[radius.__class__ is np.ndarray]
        return rho * radius + offset


def meets_hull(s_min: Lane, s_max: Lane, y: Lane, w: Lane) -> Lane:
    """Whether the slab ``|c0 z − y| ≤ w`` meets the hull of the vertex estimates, whose
    outputs ``c0 x̂_i`` span ``[s_min, s_max]``: lane arithmetic.

    The hull's outputs are exactly that interval, and some edge of the simplex spans it, so
    this is :func:`slab_cut`'s ``valid`` for some edge, with the same float expressions
    (``y − w``, ``y + w``): it is False exactly where :func:`slab_max` gives ``−inf``. False
    means the measured output contradicts the model (False for NaN too).

    :param s_min: the smallest vertex output.
    :param s_max: the largest.
    :param y: the measured output.
    :param w: the slab's half-width (:meth:`SlabModel.half_width`).
    """
    return (y - w <= s_max) & (s_min <= y + w)


def slab_max(
    x: np.ndarray, y: np.ndarray, radius: np.ndarray, slab: SlabModel, norm: Any
) -> np.ndarray:
    """The largest norm over each env's slice, ``(N,)``, ``−inf`` where the slab misses the
    hull (where (35) applies as it is): :func:`slab_cut` and :func:`along` over a batch.

    :param x: the edges' ends as lanes, ``(n, 2·n_edges, N)``: one contiguous ``(N,)`` row per
        coordinate and end, the ends being the vertex estimates ``x̂`` of
        :attr:`SlabModel.ends`.
    :param y: the measured outputs, ``(N,)``.
    :param radius: ``r_k``, the bounds on the estimates' error, ``(N,)``.
    :param slab: the precomputed slab model.
    :param norm: the composite norm (:class:`shields.norms.CompositeNorm`).
    :raises InvalidStateError: when a vertex estimate is not finite.
    """
    s = dot(slab.numbers[True][0], x)  # 0·inf = NaN, so a non-finite x̂ shows here
    if not all_finite(s):
        raise InvalidStateError("the vertex estimates must be finite; got a NaN/inf estimate")
    w = slab.half_width(radius)
    e = len(slab.edges)
    valid, t_a, t_b = slab_cut(s[:e], s[e:], y - w, y + w)  # (n_edges, N)
    t = np.concatenate((t_a, t_b)).reshape(2, *t_a.shape)
    ends = along(x[:, None, :e], x[:, None, e:], t)  # (n, 2, n_edges, N)
    squared = norm.squared_lanes(list(ends.reshape(len(x), -1)))
    rows = np.where(valid, np.sqrt(squared).reshape(t.shape), _NO_EDGE).reshape(2 * e, -1)
    # a running maximum: a reduction along the short axis of 2·n_edges rows costs more
    worst = np.maximum(rows[0], rows[1])
    for row in rows[2:]:
        np.maximum(worst, row, out=worst)
    return worst


def largest_on_slab(
    xhat: np.ndarray, y: float, radius: float, slab: SlabModel, norm: Any
) -> float | None:
    """:func:`slab_max` for one env, on Python floats; ``−inf`` when the slab misses the hull
    (where (35) applies as it is, and the output contradicts the model: :func:`meets_hull` is
    False), None when it holds all of it (where (35) is the same number, and cheaper).

    :param xhat: the vertex estimates ``(n_v, n)``.
    :param y: the measured output.
    :param radius: ``r_k``, the bound on the estimate's error.
    :param slab: the precomputed slab model.
    :param norm: the composite norm (:class:`shields.norms.CompositeNorm`).
    """
    X = xhat.tolist()
    c0 = slab.c0_list
    s = [dot(c0, x) for x in X]
    w = slab.half_width(radius)
    lo, hi = y - w, y + w
    if lo <= min(s) and max(s) <= hi:  # the slab holds the whole hull: (35) is the answer
        return None
    best, row = -math.inf, norm.row  # norms are ≥ 0: −inf stays only if no edge meets the slab
    for i, j in slab.edges:
        valid, t_a, t_b = slab_cut(s[i], s[j], lo, hi)
        if valid:
            a, b = X[i], X[j]
            top = max(
                row([along(p, q, t_a) for p, q in zip(a, b, strict=True)]),
                row([along(p, q, t_b) for p, q in zip(a, b, strict=True)]),
            )
            if top > best:
                best = top
    return best
