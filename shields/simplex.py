"""The composite norm (19)-(21) of three or more ellipsoids: an active-set search on the simplex.

``f(γ) = xᵀ Q(γ)⁻¹ x`` is convex on the simplex with ``∂f/∂γ_j = -q_j``, ``q_j = zᵀ Q_j z``,
``z = Q(γ)⁻¹ x``, and ``Σ_j γ_j q_j = f``. Weak duality gives, for every ``γ``,

    f(γ) / (1 + η) ≤ ‖x‖_c² ≤ f(γ),    η = max_j q_j / f(γ) - 1 ≥ 0,

with ``η = 0`` exactly at the optimum (the KKT conditions). The search stops once
``η ≤ _GAP_TOL`` and returns ``f(γ)`` at a feasible ``γ``: never below the norm beyond
round-off. Its faces, smallest first:

1. the best vertex ``j0`` (the smallest ``xᵀ Q_j⁻¹ x``), optimal when it passes the KKT test;
2. the edge from ``j0`` to the most violated vertex ``k``, solved exactly by :mod:`shields.edge`
   (this and stage 3 are skipped by ``method="general"``);
3. for ``n = 3``, the face of that edge and its most violated vertex, solved through its dual
   point (the meeting point of three ellipsoid boundaries, :mod:`shields.triangle`), or else
   the opposite edge of that face;
4. from there, projected Newton steps on the face of the positive weights plus the most
   violated vertex (the Hessian ``H_jk = 2 (Q_j z)ᵀ Q(γ)⁻¹ (Q_k z)``, the constraint
   ``Σ_face d = 0`` by a Lagrange multiplier), a ratio test that drops a weight reaching 0,
   Armijo backtracking, and a jump to the exact optimum whenever two weights are left.

Most optima have one or two active ellipsoids (generically at most ``n``), so stages 1-3
usually end the search. All stages are lane arithmetic (:mod:`shields.lanes`); the driver
(:class:`shields.norms.CompositeNorm`) passes each stage only the rows the previous one left
open (:func:`refine`), as Python floats when they are few."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.linalg import solve_triangular

from shields.edge import _EPS, closed_form_applies, edge_parameters, edge_value, edge_weight
from shields.lane_algebra import backward, cholesky, dot, forward, matvec, packed, pairs
from shields.lane_constants import Table, Tables
from shields.lanes import (
    Lane,
    anywhere,
    argmax,
    argmin,
    constant,
    everywhere,
    negate,
    positive,
    sqrt_positive,
    where,
)
from shields.triangle import face_weights

_GAP_TOL = 1e-13  # relative duality gap η at which the search stops
_KKT = 1.0 + _GAP_TOL  # q_j ≤ f (1 + η) for every j: the stopping test
_MAX_ITER = 200  # Newton iterations on the faces (typically fewer than 10 are used)
_ARMIJO = 60  # step halvings before a step is given up
TRIANGLE_ROUNDS = 3  # faces of three tried in turn before the Newton steps take over


class Simplex:
    """Everything the search needs about ``Q_1, ..., Q_N``, computed once.

    :param Qs: the matrices, each ``(n, n)`` symmetric positive definite.
    :param edges: prepare and use the exact edge stage (``False`` for ``method="general"``).
    """

    def __init__(self, Qs: Sequence[np.ndarray], edges: bool = True) -> None:
        N, n = len(Qs), Qs[0].shape[0]
        self.N, self.n, self.edges = N, n, edges
        self.Q = [np.asarray(Qj, dtype=float).tolist() for Qj in Qs]
        rows, cols = np.tril_indices(n)
        self.Q_lower = np.stack(Qs)[:, rows, cols].T.tolist()  # entry (a, b) of every Q_j
        R = np.stack([solve_triangular(np.linalg.cholesky(Qj), np.eye(n), lower=True) for Qj in Qs])
        # R_j = L_j⁻¹: xᵀ Q_j⁻¹ x = |R_j x|²
        self.Qinv_packed = packed(np.einsum("jba,jbc->jac", R, R)).tolist()  # Q_j⁻¹ = RᵀR
        # q_k at vertex j, in the coordinates y = R_j x: zᵀ Q_k z = yᵀ R_j Q_k R_jᵀ y
        M = np.einsum("jab,kbc,jdc->jkad", R, np.stack(Qs), R)
        # per vertex j, in one pick: γ = e_j, R_j, and the forms of q_k in y = R_j x
        self.vertex_all = Tables(np.eye(N), R, packed(M))
        if edges and N > 1:
            # The ordered edge e = j N + k, with γ the weight of Q_j: T = Vᵀ R_j and, for the
            # KKT test, G_l = T Q_l Tᵀ (then q_l = vᵀ G_l v, v = T⁻ᵀ z).
            lam = np.empty((N * N, n))
            T = np.empty((N * N, n, n))
            for j in range(N):
                for k in range(N):
                    w, V = np.linalg.eigh(0.5 * (M[j, k] + M[j, k].T))
                    lam[j * N + k], T[j * N + k] = w, V.T @ R[j]
            off = [j * N + k for j in range(N) for k in range(N) if j != k]
            self.closed = closed_form_applies(lam[off])
            self.edge_T = Table(T)
            self.edge_par = Table(edge_parameters(lam, self.closed))
            E = np.eye(N)
            # everything the edge stage reads about edge e, fetched in one pick: T, its
            # parameters, the KKT forms G_l, and its two ends (row l: the l-th entries of the
            # unit vectors e_j and e_k, so that γ = ends · (g, 1 - g))
            self.edge_all = Tables(
                T,
                self.edge_par.arr,
                packed(np.einsum("eab,lbc,edc->elad", T, np.stack(Qs), T)),
                np.stack([np.stack([E[j], E[k]], axis=1) for j in range(N) for k in range(N)]),
            )
        # Faces of exactly n = 3 ellipsoids (an edge plus a vertex, t = (j N + k) N + l) are
        # solved through their dual point; other sizes go to the Newton steps alone.
        self.triangles = edges and n == 3 and N >= 3
        if self.triangles:
            S = np.stack(Qs)
            idx = np.array([(j, k, l) for j in range(N) for k in range(N) for l in range(N)])
            self.face_Q = Table(S[idx])
            self.face_unit = Table(np.eye(N)[idx])  # γ = Σ_i β_i e_{t_i} on the face t
            self.Q_packed = packed(S).tolist()

    # ------------------------------------------------------------------------- stages
    def vertex(self, x: Sequence[Lane]) -> tuple[Any, ...]:
        """Stage 1: ``(f, γ_0, ..., γ_{N-1}, open, j0, k)`` at the best vertex ``j0``;
        ``open`` marks rows failing the KKT test, ``k`` their most violated vertex.

        :param x: the states, ``n`` lanes.
        """
        N = self.N
        xx = pairs(x)
        f, j0 = argmin(matvec(self.Qinv_packed, xx))  # xᵀ Q_j⁻¹ x
        gam, R, Mq = self.vertex_all.pick(j0)
        if N == 1:
            return (f, *gam, False, 0, 0)
        yy = pairs(matvec(R, x))
        qmax, k = argmax(matvec(Mq, yy))
        return (f, *gam, qmax > f * _KKT, j0, k)

    def edge(self, x: Sequence[Lane], j0: Lane, k: Lane) -> tuple[Any, ...]:
        """Stage 2: ``(f, γ_0, ..., γ_{N-1}, open)`` at the optimum of the edge ``j0``-``k``.

        :param x: the states, ``n`` lanes.
        :param j0: the best vertex (an index lane).
        :param k: the most violated vertex there (an index lane).
        """
        e = j0 * self.N + k
        T, par, G, ends = self.edge_all.pick(e)
        w = matvec(T, x)
        g = edge_weight(w, par, self.closed)
        f, v = edge_value(w, par, g)
        vv = pairs(v)
        qmax, _ = argmax(matvec(G, vv))
        # γ = g e_j0 + (1 - g) e_k, as arithmetic on the unit vectors (no where)
        return (f, *matvec(ends, [g, 1.0 - g]), qmax > f * _KKT)

    def faces(self, x: Sequence[Lane], *gam: Lane) -> tuple[Any, ...]:
        """Stage 4: ``(f, γ_0, ..., γ_{N-1})``, projected Newton from ``γ`` until ``η ≤ _GAP_TOL``.

        The state is scaled by its largest entry so that the tolerances meet numbers of
        order one; the value is scaled back.

        :param x: the states, ``n`` lanes.
        :param gam: the starting weights, ``N`` lanes.
        """
        s = abs(x[0])
        for xi in x[1:]:
            s = where(abs(xi) > s, abs(xi), s)
        s = where(s > 0.0, s, 1.0)
        x = [xi / s for xi in x]
        gam = list(gam)
        settled = s < 0.0  # all False, as a lane
        f_out, g_out = 0.0 * s, list(gam)
        for _ in range(_MAX_ITER):
            L = cholesky(self.assemble(gam))
            y = forward(L, x)
            f = dot(y, y)
            z = backward(L, y)
            u = [matvec(Qj, z) for Qj in self.Q]  # Q_j z
            q = [dot(z, uj) for uj in u]
            f_out = where(settled, f_out, f)
            g_out = [where(settled, a, b) for a, b in zip(g_out, gam, strict=True)]
            qmax, _ = argmax(q)
            settled = settled | (qmax <= f * _KKT)
            if everywhere(settled):
                break
            gam = self._newton_step(x, gam, L, u, q, f)
            if self.edges:
                gam = self._exact_edge(x, gam)
        return (f_out * s * s, *g_out)

    def triangle(self, x: Sequence[Lane], *gam: Lane) -> tuple[Any, ...]:
        """Stage 3 for ``n = 3``, one round: ``(f, γ_0, ..., γ_{N-1}, open)`` on the face of the
        edge optimum ``γ`` and its most violated vertex, or else on the opposite edge of that
        face (the start of the next round); ``open`` marks rows where neither passes the KKT
        test. The driver runs :data:`TRIANGLE_ROUNDS` rounds on the rows left open (an
        active-set method whose faces are solved exactly), then :meth:`faces`.

        The face is solved through its dual point by :func:`shields.triangle.face_weights`,
        started from ``u = z / √f`` at the edge optimum; ``f(γ')`` is then evaluated afresh
        at the feasible ``γ'``.

        :param x: the states, ``n`` lanes.
        :param gam: the edge optimum, ``N`` lanes.
        """
        N = self.N
        gam = list(gam)
        f, z = self.value(x, gam)
        q = matvec(self.Q_packed, pairs(z))
        count, a, b = _support(gam)
        _, c = _most_violated(q, [gj <= 0.0 for gj in gam])
        t = (a * N + b) * N + c
        QS = self.face_Q.pick(t)
        r = 1.0 / sqrt_positive(f)
        u = [zi * r for zi in z]
        beta = face_weights(QS, u, count != 2, x)
        total = beta[0] + beta[1] + beta[2]
        ok = (count == 2) & (beta[0] > 0.0) & (beta[1] > 0.0) & (beta[2] > 0.0)
        total = positive(total)
        b0, b1, b2 = beta
        E0, E1, E2 = self.face_unit.pick(t)
        g3 = [(b0 * e0 + b1 * e1 + b2 * e2) / total for e0, e1, e2 in zip(E0, E1, E2, strict=True)]
        f3, z3 = self.value(x, g3)
        qmax, _ = argmax(matvec(self.Q_packed, pairs(z3)))
        ok = ok & (qmax <= f3 * _KKT)
        if everywhere(ok):
            return (f3, *g3, negate(ok))
        # A weight of the face came out negative: the optimum may lie on the opposite edge.
        _, drop = argmin(beta)
        fe, *ge, open_e = self.edge(x, where(drop == 0, b, a), where(drop == 2, b, c))
        f3 = where(ok, f3, fe)
        g3 = [where(ok, g, h) for g, h in zip(g3, ge, strict=True)]
        return (f3, *g3, negate(ok | ((count == 2) & negate(open_e))))

    def _exact_edge(self, x: Sequence[Lane], gam: list[Lane]) -> list[Lane]:
        """Where a Newton step left exactly two positive weights, jump to the optimum of
        their edge (solved exactly instead of by further Newton steps)."""
        N = self.N
        count, a, b = _support(gam)
        two = count == 2
        if not anywhere(two):
            return gam
        e = a * N + b
        par = self.edge_par.pick(e)
        g = edge_weight(matvec(self.edge_T.pick(e), x), par, self.closed)
        return [
            where(two, where(a == j, g, 0.0) + where(b == j, 1.0 - g, 0.0), gam[j])
            for j in range(N)
        ]

    # ------------------------------------------------------------------------- helpers
    def assemble(self, gam: Sequence[Lane]) -> list[list[Lane]]:
        """The lower triangle of ``Q(γ) = Σ_j γ_j Q_j``, row by row.

        :param gam: the weights, ``N`` lanes.
        """
        flat = matvec(self.Q_lower, gam)
        if self.n == 3:  # written out with lane_algebra's n = 3 cases (bench_norms "general")
            f0, f1, f2, f3, f4, f5 = flat
            return [[f0], [f1, f2], [f3, f4, f5]]
        return [flat[i * (i + 1) // 2 : (i + 1) * (i + 2) // 2] for i in range(self.n)]

    def value(self, x: Sequence[Lane], gam: Sequence[Lane]) -> tuple[Lane, list[Lane]]:
        """``(f(γ), z = Q(γ)⁻¹ x)``.

        :param x: the states, ``n`` lanes.
        :param gam: the weights, ``N`` lanes.
        """
        L = cholesky(self.assemble(gam))
        y = forward(L, x)
        return dot(y, y), backward(L, y)

    def _newton_step(
        self,
        x: Sequence[Lane],
        gam: list[Lane],
        L: list[list[Lane]],
        u: list[list[Lane]],
        q: list[Lane],
        f: Lane,
    ) -> list[Lane]:
        N = self.N
        active = [gj > 0.0 for gj in gam]
        hi, lo = _extremes(q, active)
        spread = hi - lo
        # Free the most violated vertex once its violation beats the face's own spread.
        best, j_in = _most_violated(q, [negate(aj) for aj in active])
        add = best - f > spread
        m = [where(active[j] | (add & (j_in == j)), 1.0, 0.0) for j in range(N)]
        # Newton on the face: min -qᵀd + ½ dᵀHd subject to Σ_face d = 0, d = 0 off the face.
        v = [forward(L, uj) for uj in u]
        H = [[2.0 * dot(v[j], v[k]) for k in range(j + 1)] for j in range(N)]
        scale = H[0][0]
        for j in range(1, N):
            scale = scale + H[j][j]
        scale = positive(scale)
        A = [
            [
                m[j] * H[j][k] * m[k] if k < j else m[j] * H[j][j] + (1.0 - m[j] + 1e-14) * scale
                for k in range(j + 1)
            ]
            for j in range(N)
        ]
        C = cholesky(A)
        y1 = backward(C, forward(C, [m[j] * q[j] for j in range(N)]))
        y2 = backward(C, forward(C, m))
        nu = dot(m, y1) / positive(dot(m, y2))
        d = [y1[j] - nu * y2[j] for j in range(N)]
        drift = dot(m, d) / dot(m, m)  # keep Σ d = 0 despite round-off
        d = [d[j] - m[j] * drift for j in range(N)]
        # Ratio test: the largest step keeping γ ≥ 0, and the weight that blocks it.
        ratio = [where(d[j] < 0.0, gam[j] / positive(-d[j]), np.inf) for j in range(N)]
        t_max, j_blk = argmin(ratio)
        # A freed vertex that Newton would push negative: step towards that vertex instead (a
        # descent direction, as its violation is positive). Any other blocked step (a weight
        # lost to underflow) drops the blocking weight.
        stuck = t_max <= 0.0
        fw = stuck & add
        d = [where(fw, where(j_in == j, 1.0, 0.0) - gam[j], d[j]) for j in range(N)]
        t_max = where(fw, 1.0, t_max)
        t = where(t_max < 1.0, t_max, 1.0)
        slope = -dot(q, d)
        # Inside Newton's quadratic region the full step is taken: there the predicted decrease
        # is below the round-off of f and a value test would reject good steps.
        ok = (-slope <= 1e-8 * f) & negate(fw)
        for _ in range(_ARMIJO):
            if everywhere(ok):
                break
            ft, _z = self.value(x, [gam[j] + t * d[j] for j in range(N)])
            ok = ok | (ft <= f + 1e-4 * t * slope + 8.0 * _EPS * f)
            t = where(ok, t, 0.5 * t)
        t = where(ok, t, 0.0)
        hit = ((t == t_max) & (t > 0.0) & negate(fw)) | (stuck & negate(add))
        new = [gam[j] + t * d[j] for j in range(N)]
        new = [where((new[j] > 0.0) & negate(hit & (j_blk == j)), new[j], 0.0) for j in range(N)]
        total = new[0]
        for j in range(1, N):
            total = total + new[j]
        return [gj / total for gj in new]


def _support(gam: Sequence[Lane]) -> tuple[Lane, Lane, Lane]:
    """``(count, a, b)``: how many weights are positive, and the lowest and the highest index of
    one (0 where none is), as int lanes."""
    count, a, b = 0, 0, 0
    for j in range(len(gam) - 1, -1, -1):
        pos = gam[j] > 0.0
        count = count + pos  # a bool lane counts as 0 / 1
        b = where(pos & (count == 1), j, b)
        a = where(pos, j, a)
    return count, a, b


def _most_violated(q: Sequence[Lane], off: Sequence[Lane]) -> tuple[Lane, Lane]:
    """``(q_c, c)``: the largest ``q_j`` over the vertices marked ``off`` and its first index
    (``-1`` and 0 where none is marked)."""
    best, c = constant(q[0], -1.0), 0  # q ≥ 0, so -1 is below every candidate
    for j in range(len(q)):
        better = off[j] & (q[j] > best)
        best = where(better, q[j], best)
        c = where(better, j, c)
    return best, c


def _extremes(q: Sequence[Lane], mask: Sequence[Lane]) -> tuple[Lane, Lane]:
    """``(max, min)`` of ``q`` over the rows' masked entries (each row has at least one)."""
    hi, lo = -np.inf, np.inf
    for qj, mj in zip(q, mask, strict=True):
        hi = where(mj & (qj > hi), qj, hi)
        lo = where(mj & (qj < lo), qj, lo)
    return hi, lo


def refine(
    stage: Any, open_: Any, x: list[Any], state: tuple[Any, ...], *args: Any, few: int
) -> tuple:
    """Run ``stage(x_open, *args_open)`` on the rows marked ``open_``; merge into ``state``.

    :param stage: a stage of :class:`Simplex` (``edge``, ``triangle`` or ``faces``).
    :param open_: the rows still open (a bool lane).
    :param x: the states, ``n`` lanes.
    :param state: the previous stage's lanes (as many as the stage returns).
    :param args: the stage's further lanes.
    :param few: below this many open rows each runs in Python floats.
    """
    if open_.__class__ is bool:
        return stage(x, *args) if open_ else state
    idx = np.flatnonzero(open_)
    if idx.size == 0:
        return state
    sub_args = [a[idx] if isinstance(a, np.ndarray) else a for a in args]
    sub_x = [xi[idx] for xi in x]
    k = idx.size
    if k < few:  # few rows left: each in floats costs less than columns
        xs = np.stack(sub_x, axis=1).tolist()
        cols = [a.tolist() if isinstance(a, np.ndarray) else [a] * k for a in sub_args]
        per_row = [stage(xs[i], *(col[i] for col in cols)) for i in range(k)]
        sub = tuple(np.array([r[p] for r in per_row]) for p in range(len(per_row[0])))
    else:
        sub = stage(sub_x, *sub_args)
    merged = []
    for old, new in zip(state, sub, strict=True):
        full = np.full(open_.shape, old, dtype=np.result_type(old, new))
        full[idx] = new
        merged.append(full)
    return tuple(merged)
