"""The sampled-data matrices of the estimator's filters (9) and vertex estimates (13).

The math is in :mod:`shields.estimator`'s docstring; these functions compute its constant
matrices once, at construction: the exact one-period map of the filters, the map from the
filter state to the vertex estimates, and the table of first-order-hold error bounds ``d_k``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from shields.certificate import Certificate


def foh_filter_matrices(A0: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact one-step map of the stacked filters (9) for a period ``h``.

    :param A0: the estimator matrix ``(n, n)``.
    :param h: the period (s).
    :return: ``(Φ, G)`` with ``θ_{k+1} = Φ θ_k + G [y_k, y_{k+1}, u_k]``; ``Φ`` is
        ``(2n, 2n)``, ``G`` is ``(2n, 3)``. ``y`` is first-order held, ``u`` zero-order held.
    """
    n = A0.shape[0]
    F = A0.T
    g = np.zeros(n)
    g[0] = 1.0
    # Augmented state (θ, w, ẇ) with ẇ constant over the step: one expm gives both holds.
    aug = np.zeros((n + 2, n + 2))
    aug[:n, :n] = F
    aug[:n, n] = g
    aug[n, n + 1] = 1.0
    E = expm(aug * h)
    phi, gamma0, gamma1 = E[:n, :n], E[:n, n], E[:n, n + 1]
    Phi = np.zeros((2 * n, 2 * n))
    Phi[:n, :n] = phi
    Phi[n:, n:] = phi
    G = np.zeros((2 * n, 3))
    # θ_y: w = y_k + (y_{k+1} − y_k) s/h  ->  Γ0 y_k + Γ1 (y_{k+1} − y_k)/h
    G[:n, 0] = gamma0 - gamma1 / h
    G[:n, 1] = gamma1 / h
    G[n:, 2] = gamma0
    return Phi, G


def estimate_matrix(A0: np.ndarray, a_hat: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``M`` with ``x̂_i = M[i] θ`` for each coefficient vector ``(a_i, b_i)`` (13).

    :param A0: estimator matrix (observable canonical form of ``a_hat``).
    :param a_hat: its characteristic polynomial coefficients.
    :param a: denominator coefficients, ``(m, n)`` (plant vertices, or the true plant).
    :param b: numerator coefficients, ``(m, n)``.
    :return: shape ``(m, n, 2n)``.
    """
    n = A0.shape[0]
    powers = [np.linalg.matrix_power(A0, m) for m in range(n)]
    c0 = np.zeros(n)
    c0[0] = 1.0
    C0 = np.vstack([c0 @ P for P in powers])  # observability matrix of (c0, A0)
    C0_inv = np.linalg.inv(C0)

    def K(v: np.ndarray) -> np.ndarray:
        return np.vstack([P @ v for P in powers])

    b_y = np.asarray(a_hat)[None, :] - np.atleast_2d(a)  # (7)
    b_u = np.atleast_2d(b)  # (8)
    return np.stack([C0_inv @ np.hstack([K(by), K(bu)]) for by, bu in zip(b_y, b_u, strict=True)])


def hold_error_table(cert: Certificate, h: float, decay: float, source: float) -> np.ndarray:
    """``[d_0, ..., d_P, d_∞]`` of :mod:`shields.estimator`'s docstring, ``P`` about 8 decay
    times.

    :param cert: the certificate (its ``A0``, ``α``, plant vertices and norm).
    :param h: the period (s).
    :param decay: ``e^{−αh}``.
    :param source: ``c = Ÿ h³/12 + ε_y h``, the hold error's weight.
    """
    periods = int(min(np.ceil(8.0 / (cert.alpha * h)), 20_000))
    Phi0 = expm(cert.A0 * h)
    V = (cert.a_hat[None, :] - cert.plant.a).T  # columns b_y,i
    powers = [V]
    for _ in range(periods):
        powers.append(Phi0 @ powers[-1])
    stacked = np.stack(powers).transpose(0, 2, 1)  # (P + 1, n_vertices, n)
    g = cert.norm(stacked.reshape(-1, stacked.shape[-1])).reshape(stacked.shape[:2]).max(axis=1)
    prefix = np.concatenate([[0.0], np.cumsum(g[:-1])])  # Σ_{p<k} g_p, k = 0..P
    tail = prefix[-1] + g[-1] / (1.0 - decay)
    table = source * np.concatenate([prefix, [tail]])
    table.setflags(write=False)
    return table
