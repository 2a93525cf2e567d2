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

from shields.certificate import Certificate
from shields.errors import ShieldConfigError
from shields.filters import estimate_matrix, foh_filter_matrices, hold_error_table
from shields.lane_constants import UNIT
from shields.lanes import Lane, anywhere, everywhere, lane_like, select
from shields.slab import SLAB_AUTO_VERTICES, SlabModel, largest_on_slab, slab_max

_OFFSET_FLOOR = 1e-17  # past the table, B̂ may exceed the exact bound by at most this much
_OFFSET_MAX = 250_000  # cap on the table of offsets (2 MB as Python floats)
#: Vertices from which one env takes the largest norm by bounds (see Estimator._vertex_max).
_PRUNE_VERTICES = 4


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
            foh_table=hold_error_table(cert, h, decay, source),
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
    may use, see :meth:`Estimator.reset`) or for :data:`_OFFSET_MAX` steps, then one more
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


class Estimator:
    """The estimator's state and its two per-period rules, the filter update and ``B̂`` (35).

    The state is held in lanes (:mod:`shields.lanes`): for ``num_envs=None`` one env, with the
    step counter and ``ε̄0`` as Python numbers and ``θ`` a ``(2n,)`` row; for a batch of
    ``num_envs`` rows, ``(N,)`` arrays and ``θ (N, 2n)``. The rules are written once; only the
    numeric kernels (the matrix products, the vertex maximum and the slab) pick their numpy or
    Python form by the lane kind (:meth:`update`, :meth:`_vertex_max`, :meth:`_slab_max`),
    because a batch of one would pay numpy's per-call overhead for every lane operation. The
    products round as numpy's kernels do (``np.dot`` for one env, ``@`` for a batch), so one
    env's ``θ`` and ``B̂`` may differ from a batch's in the last bits (up to 4e-16 on the
    exoskeleton); the lane rules themselves agree bit for bit.

    :param model: precomputed matrices, see :class:`EstimatorModel`.
    :param num_envs: batch size ``N``, or None for one env in Python floats.
    :raises ShieldConfigError: for a batch size that is not a positive integer.
    """

    def __init__(self, model: EstimatorModel, num_envs: int | None = None) -> None:
        if num_envs is not None and int(num_envs) < 1:
            raise ShieldConfigError(
                f"num_envs must be >= 1, got {num_envs!r} (None: one env in Python floats)"
            )
        self.model = model
        self.num_envs = None if num_envs is None else int(num_envs)
        self._one = UNIT[self.num_envs is not None].one  # 1.0 in this estimator's lane kind
        n2 = model.Phi.shape[0]
        self._n2 = n2
        self._n = model.n
        self._n_vertices = model.cert.plant.n_vertices
        self._composite = model.cert.composite
        self.slab = SlabModel.build(model.cert, model.output_error) if model.output_slab else None
        decays, holds = offset_tables(model)
        self._last = len(decays) - 1
        # One row per env: [θ | y_k | y_{k+1} | u_k], so the update is one matrix product.
        rows = () if self.num_envs is None else (self.num_envs,)
        self._inp = np.zeros((*rows, n2 + 3))
        if self.num_envs is None:
            self._step = model.step_matrix
            # views and buffers made once: a tiny product's cost is mostly numpy's per-call work.
            # The update writes θ_next into a second row and the two swap (no copy back).
            self._spare = np.zeros(n2 + 3)
            self._theta = self._inp[:n2]
            self._spare_theta = self._spare[:n2]
            self._M = np.ascontiguousarray(model.M)
            self._xhat = np.zeros(model.M.shape[0])
            self._xhat_rows = self._xhat.reshape(self._n_vertices, self._n)
            self._decays, self._holds = decays.tolist(), holds.tolist()
            self._norms = np.zeros(self._n_vertices)
            # With many vertices, CompositeNorm.largest (bounds first, few exact norms) pays;
            # with two, its bounds cost more than both norms.
            self._prune = self._n_vertices >= _PRUNE_VERTICES
            self.steps: Lane = 0
            self.eps0: Lane = float(model.eps0_bound)
        else:
            self._stepT = np.ascontiguousarray(model.step_matrix.T)
            self._MT = np.ascontiguousarray(model.M.T)
            self._xhat = np.zeros((self.num_envs, model.M.shape[0]))
            self._decays, self._holds = decays, holds
            self._norms = np.zeros(self.num_envs * self._n_vertices)
            self.steps = np.zeros(self.num_envs, dtype=np.int64)
            self.eps0 = np.full(self.num_envs, model.eps0_bound)
        #: The vertex estimates and the error radius of the last :meth:`barrier_bound`.
        self.last_estimates: np.ndarray = np.zeros((*rows, self._n_vertices, self._n))
        self.last_radius: Lane = lane_like(model.eps0_bound + 1.0, self.eps0)
        #: Whether the slab of the last :meth:`barrier_bound` met the hull (the monitor's
        #: output check, :func:`shields.slab.meets_hull`, found on the way); None when that
        #: bound did not use the slab.
        self.last_consistent: Lane | None = None

    @property
    def theta(self) -> np.ndarray:
        """The filter states ``θ``: ``(2n,)`` for one env, ``(N, 2n)`` for a batch (a view)."""
        return self._inp[..., : self._n2]

    def reset(self, mask: np.ndarray | None = None, eps0: Lane | None = None) -> None:
        """Zero the filters (θ(0) = 0, so ε0 = x(0)) of the envs in ``mask`` (all if None).

        :param mask: boolean ``(N,)``, the envs that start a new episode (a batch only).
        :param eps0: their episode's bound ``ε̄0 ≥ ‖x(0)‖_c`` (a number, or ``(N,)``), at most
            ``max(1, model.eps0_bound)``; default the model's ``eps0_bound``.
        :raises ShieldConfigError: for a bound that is negative, not finite or too large.
        """
        eps0 = lane_like(self.model.eps0_bound if eps0 is None else eps0, self.eps0)
        chosen = eps0 if mask is None else eps0[mask]
        if not everywhere((chosen >= 0.0) & (chosen <= self.model.eps0_max)):
            raise ShieldConfigError(
                f"eps0 must lie in [0, {self.model.eps0_max}] (the tables cover that), got {chosen}"
            )
        self._inp[... if mask is None else mask, : self._n2] = 0.0
        self.steps = select(mask, 0, self.steps)
        self.eps0 = select(mask, eps0, self.eps0)

    def update(self, y_prev: Lane, y_next: Lane, u: Lane) -> None:
        """Advance the filters one period with the applied ``u`` and the samples of ``y``, and
        count the period (the one step counter: ``B̂``'s offsets and the episode's steps).

        :param y_prev: the outputs at the previous sample.
        :param y_next: the outputs at the new sample.
        :param u: the forces held over the period.
        """
        inp, n2 = self._inp, self._n2
        inp[..., n2] = y_prev
        inp[..., n2 + 1] = y_next
        inp[..., n2 + 2] = u
        # θ ← [Φ G]·[θ; y_k; y_{k+1}; u_k]
        if self.num_envs is None:
            np.dot(self._step, inp, out=self._spare_theta)
            self._inp, self._spare = self._spare, inp
            self._theta, self._spare_theta = self._spare_theta, self._theta
        else:
            inp[:, :n2] = inp @ self._stepT
        self.steps = self.steps + 1  # replaced, not written in place: reports hand it out

    def vertex_estimates(self) -> np.ndarray:
        """``x̂_i`` for every vertex (13): ``(n_vertices, n)``, or ``(N, n_vertices, n)``, in a
        buffer that the next call overwrites."""
        if self.num_envs is None:
            np.dot(self._M, self._theta, out=self._xhat)
            return self._xhat_rows
        np.matmul(self.theta, self._MT, out=self._xhat)
        return self._xhat.reshape(self.num_envs, -1, self._n)

    def barrier_bound(self, y: Lane | None = None, remainder: Lane | None = None) -> Lane:
        """``B̂`` of (35), sound in sampled data (for a batch a new array on every call:
        callers hand it out without a copy). The estimates and the error radius it used stay
        in :attr:`last_estimates` and :attr:`last_radius` (for the consistency monitor).

        :param y: the measured outputs at the current sample; with them (and
            ``model.output_slab``) the hull of the vertex estimates is narrowed to the
            estimates consistent with ``y`` (:mod:`shields.slab`). None: (35) as it is.
        :param remainder: ``R_k`` of coefficients that drift at a bounded rate
            (:mod:`shields.drift`): it widens the estimates' error radius ``r_k`` and is added
            to the bound, ``B̂ + R_k``. None: constant coefficients, (35).
        """
        xhat = self.vertex_estimates()
        initial, hold = self._offsets()
        if remainder is not None:  # the error ‖x − x̂(p_t)‖_c ≤ r_k + R_k (shields.drift)
            hold = hold + remainder
        radius = initial + hold + self._one
        self.last_estimates, self.last_radius = xhat, radius
        if self.slab is None or y is None:
            self.last_consistent = None
            worst = self._vertex_max(xhat)
        else:
            worst = self._slab_max(xhat, y, radius)
        return worst + initial + hold  # (35), in its order

    def _offsets(self) -> tuple[Lane, Lane]:
        """``(ε̄0 e_k, c_k)`` of :func:`offset_tables`; past the tables their last entries (the
        tails) bound every later value, so they are indexed with ``min(k, K)``."""
        if self.num_envs is None:
            k = min(self.steps, self._last)
            return self.eps0 * self._decays[k], self._holds[k]
        k = self.steps
        return self.eps0 * self._decays.take(k, mode="clip"), self._holds.take(k, mode="clip")

    def _vertex_max(self, xhat: np.ndarray) -> Lane:
        """``max_i ‖x̂_i‖_c`` (35)."""
        composite = self._composite
        if self.num_envs is None:
            if self._prune:  # only the largest vertex estimate matters
                return composite.largest(xhat)
            return max(composite.into(xhat, self._norms).tolist())
        norms = composite.into(xhat.reshape(-1, self._n), self._norms)
        return _row_max(norms, self._n_vertices)

    def _slab_max(self, xhat: np.ndarray, y: Lane, radius: Lane) -> Lane:
        """The largest norm over the slab's part of the hull, or (35) where the slab misses
        it (the output contradicts the model) or, for one env, holds all of it. Where it
        misses is recorded in :attr:`last_consistent`."""
        slab = self.slab
        if self.num_envs is None:
            worst = largest_on_slab(xhat, y, radius, slab, self._composite)
            self.last_consistent = worst != -math.inf
            return self._vertex_max(xhat) if worst is None or worst == -math.inf else worst
        ends = xhat if slab.ends is None else xhat[:, slab.ends]
        # lanes (n, 2·n_edges, N): each coordinate of each end contiguous over the envs
        x = np.ascontiguousarray(ends.transpose(2, 1, 0))
        worst = slab_max(x, y, radius, slab, self._composite)
        missed = worst == -np.inf
        self.last_consistent = ~missed
        if anywhere(missed):
            worst = np.where(missed, self._vertex_max(xhat), worst)
        return worst


#: Retained name of :class:`Estimator` (for a batch).
BatchEstimator = Estimator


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
    "Estimator",
    "EstimatorModel",
    "estimate_matrix",
    "foh_filter_matrices",
    "offset_tables",
]
