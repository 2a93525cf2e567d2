"""The composite norm (19)-(21) on a face of three ellipsoids in ``R^3``, through its dual point.

At an optimum ``γ`` of ``f(γ) = xᵀ Q(γ)⁻¹ x`` whose three weights are positive, the KKT
conditions make ``q_j = zᵀ Q_j z`` equal ``f`` for the three ellipsoids ``Q_j`` of the face
(``z = Q(γ)⁻¹ x``). So ``u = z / √f`` is a point where their boundaries ``uᵀ Q_j u = 1`` meet,
and ``x = Q(γ) z = Σ_j β_j Q_j u`` with ``β = √f γ``: once ``u`` is known, ``β`` follows from
one 3 x 3 linear solve, and ``γ = β / Σ β`` (feasible where every ``β_j > 0``).

:func:`face_weights` finds ``u`` by Newton's method on the three quadratic equations
``F_j(u) = uᵀ Q_j u - 1 = 0`` (Jacobian ``2 W`` with rows ``W_j = Q_j u``), started from the
optimum of an edge of the face, which satisfies two of them. It converges quadratically, in
about four steps. Each step and the final solve for ``β`` use the adjugate of ``W``
(:func:`adjugate3`). The active-set search of :mod:`shields.simplex` picks the face, evaluates
``f(γ)`` afresh at the ``γ`` found and checks it. Everything is lane arithmetic
(:mod:`shields.lanes`), written out for ``n = 3``.
"""

from __future__ import annotations

from collections.abc import Sequence

from shields.lane_algebra import dot, matvec
from shields.lanes import TINY, Lane, everywhere, where

_FACE_ITER = 8  # Newton steps towards a dual point (quadratic convergence: about 4 are used)


def face_weights(
    QS: Sequence[Sequence[Sequence[Lane]]], u: Sequence[Lane], done: Lane, x: Sequence[Lane]
) -> list[Lane]:
    """``β`` with ``x = Σ_j β_j Q_j u*`` at the meeting point ``u*`` of the three boundaries,
    found by Newton from ``u`` (rows marked ``done`` keep ``u`` as it is).

    :param QS: the three matrices ``Q_j`` of the face, each ``3 x 3`` (floats or lanes).
    :param u: the start, three lanes.
    :param done: rows not to iterate (a bool lane).
    :param x: the states, three lanes.
    """
    Q0, Q1, Q2 = QS
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = Q0
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = Q1
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = Q2
    for _ in range(_FACE_ITER):
        u0, u1, u2 = u
        # W_j = Q_j u, the rows of the Jacobian / 2 (matvec spelled out, in its order)
        W0 = [
            a00 * u0 + a01 * u1 + a02 * u2,
            a10 * u0 + a11 * u1 + a12 * u2,
            a20 * u0 + a21 * u1 + a22 * u2,
        ]
        W1 = [
            b00 * u0 + b01 * u1 + b02 * u2,
            b10 * u0 + b11 * u1 + b12 * u2,
            b20 * u0 + b21 * u1 + b22 * u2,
        ]
        W2 = [
            c00 * u0 + c01 * u1 + c02 * u2,
            c10 * u0 + c11 * u1 + c12 * u2,
            c20 * u0 + c21 * u1 + c22 * u2,
        ]
        W = [W0, W1, W2]
        if everywhere(done):
            break
        F0 = u0 * W0[0] + u1 * W0[1] + u2 * W0[2] - 1.0  # dot(u, W_j) - 1, spelled out
        F1 = u0 * W1[0] + u1 * W1[1] + u2 * W1[2] - 1.0
        F2 = u0 * W2[0] + u1 * W2[1] + u2 * W2[2] - 1.0
        (C0, C1, C2), det = adjugate3(W)  # W⁻¹ = [C_0 C_1 C_2] / det
        v0 = u0 + -0.5 * (C0[0] * F0 + C1[0] * F1 + C2[0] * F2) / det
        v1 = u1 + -0.5 * (C0[1] * F0 + C1[1] * F1 + C2[1] * F2) / det
        v2 = u2 + -0.5 * (C0[2] * F0 + C1[2] * F1 + C2[2] * F2) / det
        # a row of floats runs this body only while not done: where's calls are skipped
        if done is False:
            u = [v0, v1, v2]
        else:
            u = [where(done, u0, v0), where(done, u1, v1), where(done, u2, v2)]
        # Quadratic convergence: a step taken from |F| ≤ 1e-8 lands within round-off.
        done = done | ((abs(F0) + abs(F1) + abs(F2)) <= 1e-8)
    else:
        W = [matvec(Q0, u), matvec(Q1, u), matvec(Q2, u)]
    C, det = adjugate3(W)
    return [dot(Cj, x) / det for Cj in C]  # Wᵀ β = x


def adjugate3(W: Sequence[Sequence[Lane]]) -> tuple[list[list[Lane]], Lane]:
    """``(C, det)`` for a 3 x 3 matrix with rows ``W_j``: ``C_j`` are the cross products of the
    other two rows (the columns of ``det · W⁻¹``), ``det`` guarded away from 0.

    :param W: the three rows, each three lanes.
    """
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = W
    # the three cross products, spelled out
    C0 = [b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0]
    C1 = [c1 * a2 - c2 * a1, c2 * a0 - c0 * a2, c0 * a1 - c1 * a0]
    C = [C0, C1, [a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]]
    det = a0 * C0[0] + a1 * C0[1] + a2 * C0[2]
    return C, where(abs(det) > TINY, det, TINY)
