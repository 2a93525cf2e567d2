"""The LMIs of (33)-(34) evaluated without a solver: eigenvalues, scales and decay rates.

:class:`shields.Certificate` re-checks every LMI with these (so a certificate can be verified
anywhere, with numpy alone), and :func:`shields.synthesize` uses :func:`decay_rate` to pick the
estimator of (34) among the solver's candidates.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eigh


def max_eig(M: np.ndarray) -> float:
    """Largest eigenvalue of the symmetric part of ``M``.

    :param M: a square matrix.
    """
    return float(np.linalg.eigvalsh((M + M.T) / 2.0).max())


def spec_norm(M: np.ndarray) -> float:
    """Spectral norm (largest singular value) of ``M``.

    :param M: a matrix.
    """
    return float(np.linalg.norm(M, 2))


def decay_lmi(A: np.ndarray, Q: np.ndarray, rate: float) -> tuple[float, float]:
    """``(λ_max(A Q + Q Aᵀ + 2 rate Q), scale)``: the decay LMI of (33)/(34) and its scale.

    :param A: the system matrix ``(n, n)`` (a closed-loop vertex, or ``A0``).
    :param Q: the ellipsoid matrix ``(n, n)``.
    :param rate: the decay rate (``α0`` or ``α``).
    """
    M = A @ Q + Q @ A.T + 2.0 * rate * Q
    scale = 2.0 * spec_norm(A) * spec_norm(Q) + 2.0 * abs(rate) * spec_norm(Q)
    return max_eig(M), max(scale, np.finfo(float).tiny)


def decay_rate(A: np.ndarray, Q: list[np.ndarray] | np.ndarray) -> float:
    """Largest ``α`` with ``A Q_j + Q_j Aᵀ + 2 α Q_j ⪯ 0`` for every ``j`` (exact, no solver).

    For one ``Q`` it is the smallest generalized eigenvalue of ``(-(A Q + Q Aᵀ), 2 Q)``.

    :param A: the system matrix ``(n, n)``.
    :param Q: one ellipsoid matrix ``(n, n)`` or a list of them.
    """
    Qs = [Q] if np.ndim(Q) == 2 else list(Q)
    return float(min(eigh(-(A @ Qj + Qj @ A.T), 2.0 * Qj, eigvals_only=True).min() for Qj in Qs))
