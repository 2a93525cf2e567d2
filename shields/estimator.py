"""Identifier-based estimator (6)-(13) and the barrier bound (35), exact in sampled data.

The sensitivity filters (9)::

    θ̇_y = A0ᵀ θ_y + c0ᵀ y,     θ̇_u = A0ᵀ θ_u + c0ᵀ u,     θ(0) = 0

are stacked as ``θ = [θ_y; θ_u]`` (length ``2n``) and discretised exactly for a period ``h``
with the matrix exponential: zero-order hold on ``u`` (the env really holds it) and
first-order hold on ``y`` (linear between the samples ``y_k``, ``y_{k+1}``, both known once the
step returns). Lemma 1 gives ``x̂ = E_y b_y + E_u b_u`` with ``E = C0⁻¹ Θᵀ``; since
``(Θ_yᵀ b)_m = (A0^m b)ᵀ θ_y``, the estimate at every plant vertex ``i`` is one constant
matrix times ``θ``: ``x̂_i = M_i θ`` with ``M_i = C0⁻¹ [K(â − a_i), K(b_i)]`` and ``K(v)`` the
matrix of rows ``(A0^m v)ᵀ``. All vertices at once: ``X̂ = M θ``, ``M`` of shape
``(n_vertices·n, 2n)``.

The barrier bound (17), (23), (35)::

    B(x) = ‖x‖_c − 1  ≤  B̂ = max_i ‖x̂_i‖_c + e^{−α t} ε̄0 + d_k − 1

holds because ``x = x̂(true) + e^{A0 t} ε0`` (Lemma 1), ``x̂`` is affine in the coefficients so
``‖x̂(true)‖_c ≤ max_i ‖x̂_i‖_c`` (Lemma 3), (34) makes ``‖e^{A0 t} ε0‖_c ≤ e^{−αt}‖ε0‖_c``,
and ``ε0 = x(0)`` because ``θ(0) = 0``. ``d_k`` bounds what the first-order hold misses:
the error ``δ_i`` of ``x̂_i`` obeys ``δ̇ = A0 δ + (â − a_i) e(t)`` with ``e = y − y_lin``, and
``|e(s)| ≤ s(h − s)/2 · Ÿ`` inside a step where ``|ÿ| ≤ Ÿ``. The step ``p`` periods ago
therefore contributes at most ``c · g_p`` with ``c = Ÿ h³/12`` and
``g_p = max_i ‖e^{A0 p h} (â − a_i)‖_c`` (later flow only contracts, by (34)), so
``d_k = c Σ_{p<k} g_p``. ``g_p`` is tabulated up to ``P`` periods, and past it
``g_{P+q} ≤ e^{−αhq} g_P`` bounds the tail: ``d_∞ = c (Σ_{p<P} g_p + g_P / (1 − e^{−αh}))``.

A measured ``y`` that is off by at most ``ε_y`` (sensor error, or the float32 rounding of an
observation) enters the same way: the interpolated ``y`` is then off by at most ``ε_y``
everywhere, which adds ``ε_y h`` to ``c``.
The measured output narrows the bound further: :mod:`shields.slab`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from shields.certificate import Certificate
from shields.errors import ShieldConfigError
from shields.slab import SLAB_AUTO_VERTICES, SlabModel, slab_max

_OFFSET_FLOOR = 1e-17  # past the table, B̂ may exceed the exact bound by at most this much
_OFFSET_MAX = 250_000  # cap on the table of offsets (2 MB as Python floats)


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


def _hold_error_table(cert: Certificate, h: float, decay: float, source: float) -> np.ndarray:
    """``[d_0, ..., d_P, d_∞]`` of the module docstring, ``P`` about 8 decay times."""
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


@dataclass(frozen=True, eq=False)
class EstimatorModel:
    """Precomputed matrices of the sampled-data estimator for one certificate and period.

    :param Phi: filter transition ``(2n, 2n)``.
    :param G: filter input map ``(2n, 3)`` for ``[y_k, y_{k+1}, u_k]``.
    :param M: stacked vertex estimate map ``(n_vertices·n, 2n)``.
    :param decay: ``e^{−αh}``.
    :param foh_table: ``d_k`` for ``k = 0..P`` followed by ``d_∞`` (index it with
        ``min(k, P + 1)``).
    :param output_error: ``ε_y``, the bound on the error of the measured output.
    :param output_slab: narrow the hull by the measured output (module docstring).
    """

    cert: Certificate
    h: float
    eps0_bound: float
    Phi: np.ndarray
    G: np.ndarray
    M: np.ndarray
    decay: float
    foh_table: np.ndarray
    output_error: float = 0.0
    output_slab: bool = False

    @classmethod
    def build(
        cls,
        cert: Certificate,
        h: float,
        *,
        eps0_bound: float = 1.0,
        radius: float | None = None,
        output_error: float = 0.0,
        output_slab: bool | None = None,
    ) -> EstimatorModel:
        """Precompute for period ``h``.

        :param cert: the certificate whose ``A0``, ``α`` and ellipsoids the estimator uses.

        :param h: control period (s).
        :param eps0_bound: ``ε̄0 ≥ ‖x(0)‖_c``.
        :param radius: the bound holds while ``‖x‖_c ≤ radius`` (it sets ``Ÿ``); default
            ``max(1, ε̄0)``, which a shield guarantees by keeping the state in ``Ω_c``.
        :param output_error: ``ε_y``, a bound on ``|y_measured − y|`` at the samples.
        :param output_slab: narrow the vertices' hull by the measured output; None: when the
            plant has at most :data:`SLAB_AUTO_VERTICES` vertices, where its ``2·C(n_v, 2)``
            candidate points cost at most twice the ``n_v`` vertex norms of (35).
        :raises ShieldConfigError: for ``h``, ``eps0_bound``, ``radius`` or ``output_error``
            out of range.
        """
        if not np.isfinite(h) or h <= 0.0:
            raise ShieldConfigError(f"period h must be finite and > 0, got {h!r}")
        if not np.isfinite(eps0_bound) or eps0_bound < 0.0:
            raise ShieldConfigError(f"eps0_bound must be finite and >= 0, got {eps0_bound!r}")
        Phi, G = foh_filter_matrices(cert.A0, h)
        M = estimate_matrix(cert.A0, cert.a_hat, cert.plant.a, cert.plant.b)
        radius = max(1.0, eps0_bound) if radius is None else float(radius)
        if not np.isfinite(radius) or radius <= 0.0:
            raise ShieldConfigError(f"radius must be finite and > 0, got {radius!r}")
        if not np.isfinite(output_error) or output_error < 0.0:
            raise ShieldConfigError(f"output_error must be finite and >= 0, got {output_error!r}")
        ydd = cert.output_derivative_bound(2, radius=radius)
        decay = float(np.exp(-cert.alpha * h))
        source = ydd * h**3 / 12.0 + output_error * h
        return cls(
            cert=cert,
            h=float(h),
            eps0_bound=float(eps0_bound),
            Phi=Phi,
            G=G,
            M=M.reshape(-1, M.shape[-1]),
            decay=decay,
            foh_table=_hold_error_table(cert, h, decay, source),
            output_error=float(output_error),
            output_slab=bool(
                cert.plant.n_vertices <= SLAB_AUTO_VERTICES if output_slab is None else output_slab
            ),
        )

    @property
    def n(self) -> int:
        """Plant order ``n``."""
        return self.cert.A0.shape[0]

    @property
    def step_matrix(self) -> np.ndarray:
        """``[Φ G]``, ``(2n, 2n + 3)``: ``θ_{k+1} = [Φ G]·[θ_k; y_k; y_{k+1}; u_k]``."""
        return np.hstack([self.Phi, self.G])

    @property
    def eps0_max(self) -> float:
        """``max(1, ε̄0)``: the largest initial-error bound an episode may use (the hold-error
        bound ``Ÿ`` holds on that level set)."""
        return max(1.0, self.eps0_bound)

    @property
    def foh_bound_limit(self) -> float:
        """``d_∞ ≥ d_k`` for every ``k``."""
        return float(self.foh_table[-1])


def offset_tables(model: EstimatorModel) -> tuple[np.ndarray, np.ndarray]:
    """The parts of ``B̂`` (35) that depend only on the step ``k``: ``B̂ = max_i ‖x̂_i‖_c +
    ε̄0·e_k + c_k`` with ``e_k = e^{−αkh}`` and ``c_k = d_k − 1``.

    Both are tabulated for ``k < K``, until ``ε̄0_max e^{−αkh}`` falls below
    :data:`_OFFSET_FLOOR` (``ε̄0_max = max(1, ε̄0)``, the largest initial-error bound an episode
    may use, see :meth:`BatchEstimator.reset`) or for :data:`_OFFSET_MAX` steps, then one more
    entry each, ``e_K`` and ``d_∞ − 1``, which bound every later value from above (both
    sequences fall or stay): indexed with ``min(k, K)`` the bound stays sound.

    :param model: the estimator's precomputed model.
    :return: ``([e_0, ..., e_{K−1}, e_K], [c_0, ..., c_{K−1}, d_∞ − 1])``.
    """
    foh, decay = model.foh_table, model.decay
    steps = max(len(foh) - 1, math.ceil(math.log(_OFFSET_FLOOR / model.eps0_max) / math.log(decay)))
    k = np.arange(min(steps, _OFFSET_MAX) + 1)
    decays = decay**k
    holds = foh[np.minimum(k, len(foh) - 1)] - 1.0
    holds[-1] = float(foh[-1]) - 1.0
    return decays, holds


class BatchEstimator:
    """The estimator for a batch of envs: filter states ``θ (N, 2n)`` and step counters.

    :param model: precomputed matrices, see :class:`EstimatorModel`.
    :param num_envs: batch size ``N``.
    :raises ShieldConfigError: if ``num_envs < 1``.
    """

    def __init__(self, model: EstimatorModel, num_envs: int = 1) -> None:
        if int(num_envs) < 1:
            raise ShieldConfigError(f"num_envs must be >= 1, got {num_envs!r}")
        self.model = model
        self.num_envs = int(num_envs)
        n2 = model.Phi.shape[0]
        self._n2 = n2
        self._n = model.n
        # One row per env: [θ | y_k | y_{k+1} | u_k], so the update is one matmul.
        self._inp = np.zeros((self.num_envs, n2 + 3))
        self._stepT = np.ascontiguousarray(model.step_matrix.T)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self._MT = np.ascontiguousarray(model.M.T)
        self._xhat = np.zeros((self.num_envs, model.M.shape[0]))
        self._n_vertices = model.cert.plant.n_vertices
        self._norms = np.zeros(self.num_envs * self._n_vertices)
        self._composite = model.cert.composite
        self._decays, self._holds = offset_tables(model)
        self.eps0 = np.full(self.num_envs, model.eps0_bound)
        self.slab = SlabModel.build(model.cert, model.output_error) if model.output_slab else None

    @property
    def theta(self) -> np.ndarray:
        """The filter states ``θ``, shape ``(N, 2n)`` (a view)."""
        return self._inp[:, : self._n2]

    def reset(self, mask: np.ndarray | None = None, eps0: np.ndarray | float | None = None) -> None:
        """Zero the filters (θ(0) = 0, so ε0 = x(0)) of the envs in ``mask`` (all if None).

        :param mask: boolean ``(N,)``, the envs that start a new episode.
        :param eps0: their episode's bound ``ε̄0 ≥ ‖x(0)‖_c`` (a number or ``(N,)``), at most
            ``max(1, model.eps0_bound)``; default the model's ``eps0_bound``.
        :raises ShieldConfigError: for a bound that is negative, not finite or too large.
        """
        sel = slice(None) if mask is None else mask
        if eps0 is None:
            eps0 = self.model.eps0_bound
        eps0 = np.broadcast_to(np.asarray(eps0, dtype=float), self.eps0.shape)
        if not np.all((eps0[sel] >= 0.0) & (eps0[sel] <= self.model.eps0_max)):
            raise ShieldConfigError(
                f"eps0 must lie in [0, {self.model.eps0_max}] (the tables cover that), got "
                f"{eps0[sel]}"
            )
        self.theta[sel] = 0.0
        self.steps[sel] = 0
        self.eps0[sel] = eps0[sel]

    def update(self, y_prev: np.ndarray, y_next: np.ndarray, u: np.ndarray) -> None:
        """Advance the filters one period with the applied ``u`` and the samples of ``y``.

        :param y_prev: the outputs at the previous sample, ``(N,)``.
        :param y_next: the outputs at the new sample, ``(N,)``.
        :param u: the forces held over the period, ``(N,)``.
        """
        inp, n2 = self._inp, self._n2
        inp[:, n2] = y_prev
        inp[:, n2 + 1] = y_next
        inp[:, n2 + 2] = u
        inp[:, :n2] = inp @ self._stepT
        self.steps += 1

    def vertex_estimates(self) -> np.ndarray:
        """``x̂_i`` for every env and vertex, shape ``(N, n_vertices, n)`` (13)."""
        np.matmul(self.theta, self._MT, out=self._xhat)
        return self._xhat.reshape(self.num_envs, -1, self._n)

    def barrier_bound(self, y: np.ndarray | None = None) -> np.ndarray:
        """``B̂`` of (35) for every env, shape ``(N,)``, sound in sampled data (a new array on
        every call: callers hand it out without a copy).

        :param y: the measured outputs at the current sample, ``(N,)``; with them (and
            ``model.output_slab``) the hull of the vertex estimates is narrowed to the
            estimates consistent with ``y`` (:mod:`shields.slab`). None: (35) as it is.
        """
        xhat = self.vertex_estimates()
        # Past the tables their last entries (the tails) bound every later value: mode="clip"
        # indexes with min(k, K) (k >= 0) in one call; the method is cheaper than np.take.
        k = self.steps
        initial = self.eps0 * self._decays.take(k, mode="clip")
        hold = self._holds.take(k, mode="clip")
        if self.slab is None or y is None:
            worst = self._vertex_max(xhat)
        else:
            ends = xhat if self.slab.ends is None else xhat[:, self.slab.ends]
            # lanes (n, 2·n_edges, N): each coordinate of each end contiguous over the envs
            x = np.ascontiguousarray(ends.transpose(2, 1, 0))
            worst = slab_max(x, y, initial + hold + 1.0, self.slab, self._composite)
            if worst.min() == -np.inf:  # the output contradicts the model: (35) as it is
                worst = np.where(worst == -np.inf, self._vertex_max(xhat), worst)
        bound = worst + initial
        bound += hold  # (worst + ε̄0 e_k) + c_k, in the order of (35)
        return bound

    def _vertex_max(self, xhat: np.ndarray) -> np.ndarray:
        # one row per (env, vertex); reshaped here, not kept as a view, since a pickled or
        # copied estimator would get a view of its own that no longer aliases ``_xhat``
        norms = self._composite.into(xhat.reshape(-1, self._n), self._norms)
        return _row_max(norms, self._n_vertices)


def _row_max(flat: np.ndarray, width: int) -> np.ndarray:
    """The maximum of each row of ``flat.reshape(-1, width)``, as a running maximum of strided
    slices: a reduction along the short axis costs some 20 times more at N = 512. For
    ``width = 1`` the result is a view of ``flat``, which is safe where the caller's next
    operation makes a new array (as ``barrier_bound``'s sum does)."""
    worst = flat if width == 1 else np.maximum(flat[0::width], flat[1::width])
    for i in range(2, width):
        np.maximum(worst, flat[i::width], out=worst)
    return worst


__all__ = [
    "BatchEstimator",
    "EstimatorModel",
    "estimate_matrix",
    "foh_filter_matrices",
    "offset_tables",
]
