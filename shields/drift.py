"""The barrier bound (35) for coefficients that drift at a bounded rate (an extension of the paper).

**The remainder.** In observable canonical form ``ẋ = A0 x + b_y(p) y + b_u(p) u`` with
``b_y = â − a(p)`` (7) and ``b_u = b(p)`` (8). The filters (9)-(12) give, by Lemma 1 (13), the
frozen estimate ``x̂(p_t) = E_y b_y(p_t) + E_u b_u(p_t)`` at today's coefficients ``p_t``, which
solves ``ẋ̂ = A0 x̂ + b_y(p_t) y + b_u(p_t) u`` from 0. Variation of constants on the plant then
gives, for any path ``p_τ`` in the polytope::

    x(t) = e^{A0 t} x0 + x̂(p_t) + r(t),
    r(t) = ∫_0^t e^{A0 (t−τ)} [(b_y(p_τ) − b_y(p_t)) y(τ) + (b_u(p_τ) − b_u(p_t)) u(τ)] dτ.

``x̂(p_t)`` is affine in ``p_t``, so ``‖x̂(p_t)‖_c ≤ max_i ‖x̂_i‖_c`` (Lemma 3, (17)); (34) gives
``‖e^{A0 t} z‖_c ≤ e^{−αt} ‖z‖_c`` (23); and the first-order-hold error ``d_k`` of
:mod:`shields.estimator` bounds the frozen estimate's sampling error at every ``p_t`` (it is a
maximum over the vertices of an expression affine in ``p_t``). By the triangle inequality::

    B(x) = ‖x‖_c − 1  ≤  B̂ + ‖r(t)‖_c  ≤  B̂ + R_k,

with ``B̂`` of (35). With ``p = (a, b)`` the difference is ``b_y(p_τ) − b_y(p_t) = −Δa`` and
``b_u(p_τ) − b_u(p_t) = Δb`` for ``Δp = p_τ − p_t``.

*A segment* (two vertices, or collinear ones; the exoskeleton): ``p = v0 + λ d``, ``λ ∈ [0, 1]``,
``d = (d_a, d_b)``. A rate ``‖ṗ‖_∞ ≤ ρ`` gives ``|λ_τ − λ_t| ≤ min(ρ s / ‖d‖_∞, 1)``, ``s = t − τ``.
When ``d_a = γ w`` and ``d_b = β w`` share one direction ``w`` the integrand is
``e^{A0 s} w (λ_τ − λ_t)(β u − γ y)``: one *channel*. On the exoskeleton ``kh`` moves ``a2`` and
``b2`` together, ``w = e_2``, ``β = γ = Δkh``, and this is exactly::

    ‖r(t)‖_c ≤ ∫_0^t ‖e^{A0 s} e_2‖_c · min(ρ s, Δkh) · |u − y|(t − s) ds.

Otherwise the triangle inequality splits it into two channels, ``(d_b, u)`` and ``(d_a, y)``.

*Any other polytope*: a bound ``|ṗ_m| ≤ ρ_m`` per coefficient (a scalar ``ρ`` is ``‖ṗ‖_∞ ≤ ρ``)
gives ``|Δp_m| ≤ min(ρ_m s, range_m)`` and one channel ``(e_m, y)`` per moving ``a_m``, one
``(e_m, u)`` per moving ``b_m``. This is sound but looser than a segment's single channel.

*Refused*: a drift of ``a1`` or ``b1``. Then ``ÿ`` gains ``−ȧ1 y + ḃ1 u``, which the estimator's
hold bound ``d_k`` (from ``|ÿ|`` at frozen coefficients) does not cover, and ``c0 A(p)²`` is no
longer affine in ``p``. :class:`shields.errors.ShieldConfigError` says so.

**Sampled data.** With channels ``c`` of direction ``v_c``, rate ``ρ_c``, cap ``κ_c`` and signal
``σ_c = β_c u − γ_c y``: ``‖r(kh)‖_c ≤ Σ_c Σ_{p<k} w_c[p] S_c[k−1−p]`` where ``S_c[j]`` bounds
``|σ_c|`` over period ``j`` and ``w_c[p] ≥ ∫_{ph}^{(p+1)h} ‖e^{A0 s} v_c‖_c min(ρ_c s, κ_c) ds``.
``w_c`` splits each period into ``L`` parts and takes the norm at each part's start: by (34) it
only falls later. ``u`` is held, and ``y`` between samples is within ``Ÿ h²/8 + ε_y`` of the
line through the measured samples (the estimator's first-order-hold bound, ``Ÿ`` over
``radius·Ω_c``). So ``S_c = max(|β u − γ y_k|, |β u − γ y_{k+1}|) + |γ| (Ÿh²/8 + ε_y)``,
capped by ``|β||u| + |γ| Y`` with ``Y = radius · max_{Ω_c} |c0 x|``. The table covers ``K``
periods; older periods add at most ``T_c · max S_c`` (their running maximum), with
``T_c = ‖e^{A0 Kh} v_c‖_c · min(κ_c/α, ρ_c (Kh/α + 1/α²))``. Per step: one ``O(K)`` dot product
on a ring buffer, no solver.

**The slab.** :mod:`shields.slab` takes ``‖x − x̂(p_t)‖_c ≤ r_k``; with drift the error is
``r_k + R_k``, so the half-width is ``ρ_{c0} (r_k + R_k) + ε_y`` (``|c0 r| ≤ ‖r‖_c ρ_{c0}``,
``ρ_{c0} = max_{Ω_c}|c0 x|``) and the bound ``max_P ‖z‖_c + r_k + R_k − 1``.

**Between samples and the backup, under drift.** :mod:`shields.margin` bounds *rates* at an
instant: the rise rate ``ρ_i(r)`` and the backup's ``σ`` maximise, over boundary directions
``v``, an expression that for fixed ``v`` is affine in ``(A(p), b(p))``, hence in ``p``; its
supremum over the polytope is at a vertex, so ``sup_p ρ_p(r) ≤ max_i ρ_i(r)``. The comparison
ODE uses only the rate at each instant, so the rise margin ``m`` holds for any path ``p_τ`` in
the polytope, however fast. ``Ẏ`` (the held backup's mismatch) bounds
``|c0 A(p) x + c0 b(p) u|``, also affine in ``p``. The ellipsoids share one ``Q_j`` over all
vertices and the LMIs (33) are linear in ``p``, so each stays invariant for time-varying
``p``. No margin needs extending: the switch uses ``B̂ + R_k`` where it used ``B̂``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from shields.certificate import Certificate
from shields.errors import InvalidStateError, ShieldConfigError

#: Parts per period in the kernel's quadrature (an upper sum; finer only tightens it).
SUBDIVISIONS = 8
#: Longest table, in periods.
_HORIZON_MAX = 20_000
#: Relative slack on the tables: covers the rounding of the repeated ``expm`` products.
_TABLE_SLACK = 1e-9
#: Coefficients whose spread over the polytope is below this (relative) do not move.
_RANGE_TOL = 1e-12


@dataclass(frozen=True)
class Channel:
    """One term of the remainder: direction ``v``, rate ``ρ``, cap ``κ`` and signal ``β u − γ y``.

    :param v: the direction ``v_c`` (``n``,).
    :param rate: ``ρ_c``, the bound on the rate of the channel's scalar (1/s).
    :param cap: ``κ_c``, the bound on the scalar's total change.
    :param beta: weight of ``u`` in the signal.
    :param gamma: weight of ``y`` in the signal.
    """

    v: tuple[float, ...]
    rate: float
    cap: float
    beta: float
    gamma: float


def drift_channels(cert: Certificate, rate_bound: float | np.ndarray) -> list[Channel]:
    """The channels of the module docstring for the certificate's polytope.

    :param cert: the certificate (its plant's vertices).
    :param rate_bound: ``ρ ≥ 0`` bounding ``‖ṗ‖_∞`` (a float), or ``2n`` per-coefficient bounds
        ``(ρ_a1, …, ρ_an, ρ_b1, …, ρ_bn)`` on ``|ȧ_m|``, ``|ḃ_m|``.
    :return: the channels (none when nothing can move).
    :raises ShieldConfigError: for a bad rate, or a drift of ``a1`` or ``b1``.
    """
    n = cert.n
    V = np.hstack([cert.plant.a, cert.plant.b])  # (n_vertices, 2n): p = (a, b)
    rates = np.asarray(rate_bound, dtype=float)
    rates = np.full(2 * n, float(rates)) if rates.ndim == 0 else rates
    if rates.shape != (2 * n,) or not np.all(np.isfinite(rates) & (rates >= 0.0)):
        raise ShieldConfigError(
            f"rate_bound must be a finite number >= 0 or {2 * n} of them (ρ_a1..ρ_an, "
            f"ρ_b1..ρ_bn, 1/s), got {rate_bound!r}"
        )
    spread = V.max(axis=0) - V.min(axis=0)
    moving = (spread > _RANGE_TOL * np.maximum(1.0, np.abs(V).max(axis=0))) & (rates > 0.0)
    for m, name in ((0, "a1"), (n, "b1")):
        if moving[m]:
            raise ShieldConfigError(
                f"rate_bound lets {name} drift (range {spread[m]:g}, rate {rates[m]:g}/s): a "
                f"moving {name} adds −ȧ1·y + ḃ1·u to ÿ, which the estimator's first-order-hold "
                f"bound does not cover, so no sound remainder is computed. Give 0 as {name}'s "
                "rate (per-coefficient rate_bound), or certify a plant in which it is fixed."
            )
    if not moving.any():
        return []
    diffs = V - V[0]
    _, sv, vt = np.linalg.svd(diffs)
    if sv.size and (sv.size < 2 or sv[1] <= 1e-9 * sv[0]):  # collinear: a segment
        along = diffs @ vt[0]
        d = V[np.argmax(along)] - V[np.argmin(along)]  # from one end to the other, as given
        scale = np.abs(d)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam_rate = float(np.min(np.where(scale > 0.0, rates / scale, np.inf)))
        if lam_rate == 0.0:
            return []
        d_a, d_b = d[:n], d[n:]
        return _segment_channels(d_a, d_b, lam_rate)
    return [
        Channel(tuple(np.eye(n)[m % n]), float(rates[m]), float(spread[m]), *_signal(m, n))
        for m in np.flatnonzero(moving)
    ]


def _signal(m: int, n: int) -> tuple[float, float]:
    return (0.0, 1.0) if m < n else (1.0, 0.0)  # a_m multiplies y, b_m multiplies u


def _segment_channels(d_a: np.ndarray, d_b: np.ndarray, lam_rate: float) -> list[Channel]:
    """One channel when ``d_a ∥ d_b`` (the exoskeleton), two otherwise (module docstring)."""
    w = d_b if np.any(d_b != 0.0) else d_a
    w = w / np.abs(w).max()
    beta, gamma = float(d_b @ w / (w @ w)), float(d_a @ w / (w @ w))
    scale = max(np.abs(d_a).max(), np.abs(d_b).max())
    if np.allclose(d_b, beta * w, rtol=0, atol=1e-12 * scale) and np.allclose(
        d_a, gamma * w, rtol=0, atol=1e-12 * scale
    ):
        return [Channel(tuple(w.tolist()), lam_rate, 1.0, beta, gamma)]
    return [
        Channel(tuple(vec.tolist()), lam_rate, 1.0, *_signal(m, 1))
        for m, vec in ((1, d_b), (0, d_a))
        if np.any(vec != 0.0)
    ]


def _ramp_integral(s: np.ndarray, rate: float, cap: float) -> np.ndarray:
    """``∫_0^s min(ρ σ, κ) dσ``, elementwise."""
    knee = cap / rate
    return np.where(s <= knee, 0.5 * rate * s * s, cap * s - 0.5 * cap * knee)


def _kernel_table(
    cert: Certificate, h: float, ch: Channel, periods: int, parts: int
) -> tuple[np.ndarray, float]:
    """``(w_c[0..K−1], T_c)`` of the module docstring."""
    step = expm(cert.A0 * (h / parts))
    z = np.empty((periods * parts + 1, cert.n))
    z[0] = ch.v
    for m in range(periods * parts):
        z[m + 1] = step @ z[m]
    norms = cert.norm(z)
    s = np.arange(periods * parts + 1) * (h / parts)
    pieces = np.diff(_ramp_integral(s, ch.rate, ch.cap))  # ∫ over each part
    w = (norms[:-1] * pieces).reshape(periods, parts).sum(axis=1)
    t_end, a = periods * h, cert.alpha
    tail = float(norms[-1]) * min(ch.cap / a, ch.rate * (t_end / a + 1.0 / a**2))
    return w * (1.0 + _TABLE_SLACK), tail * (1.0 + _TABLE_SLACK)


@dataclass(frozen=True, eq=False)
class DriftModel:
    """The precomputed remainder bound for one certificate, period and rate.

    :param h: control period (s).
    :param channels: the channels (:func:`drift_channels`).
    :param weights: ``w_c[p]``, ``(C, K)``.
    :param tail: ``T_c``, ``(C,)``.
    :param beta: ``β_c``, ``(C,)``.
    :param gamma: ``γ_c``, ``(C,)``.
    :param y_hold: ``Ÿ h²/8 + ε_y``: how far ``y`` strays from the line through its samples.
    :param y_max: ``Y = radius · max_{Ω_c}|c0 x|``.
    :param u_max: ``ū``, the largest admissible force.
    """

    h: float
    channels: tuple[Channel, ...]
    weights: np.ndarray
    tail: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray
    y_hold: float
    y_max: float
    u_max: float

    @classmethod
    def build(
        cls,
        cert: Certificate,
        dt: float,
        rate_bound: float | np.ndarray,
        *,
        radius: float = 1.0,
        output_error: float = 0.0,
        horizon: int | None = None,
        parts: int = SUBDIVISIONS,
    ) -> DriftModel:
        """Tabulate the kernels (offline).

        :param cert: the certificate enforced.
        :param dt: control period ``h`` (s).
        :param rate_bound: see :func:`drift_channels`.
        :param radius: the state stays in ``radius·Ω_c`` (sets ``Ÿ`` and ``Y``); use the
            estimator's (``max(1, ε̄0)``).
        :param output_error: ``ε_y``, the bound on the error of the measured output.
        :param horizon: ``K``, periods in the table; default about ``8/α`` seconds.
        :param parts: ``L``, parts per period in the quadrature.
        :raises ShieldConfigError: for bad arguments or a drift it cannot bound.
        """
        if not np.isfinite(dt) or dt <= 0.0:
            raise ShieldConfigError(f"dt must be finite and > 0, got {dt!r}")
        if not (np.isfinite(radius) and radius > 0.0 and np.isfinite(output_error)) or (
            output_error < 0.0
        ):
            raise ShieldConfigError(
                f"radius must be finite and > 0 and output_error finite and >= 0, got "
                f"radius={radius!r}, output_error={output_error!r}"
            )
        K = int(np.ceil(8.0 / (cert.alpha * dt))) if horizon is None else int(horizon)
        if not 1 <= K <= _HORIZON_MAX or int(parts) < 1:
            raise ShieldConfigError(
                f"horizon must lie in [1, {_HORIZON_MAX}] periods and parts >= 1, got horizon="
                f"{horizon!r} (K = {K}), parts={parts!r}"
            )
        channels = tuple(drift_channels(cert, rate_bound))
        tables = [_kernel_table(cert, float(dt), ch, K, int(parts)) for ch in channels]
        weights = np.array([w for w, _ in tables]).reshape(len(channels), K)
        ydd = cert.output_derivative_bound(2, radius=float(radius))
        model = cls(
            h=float(dt),
            channels=channels,
            weights=weights,
            tail=np.array([t for _, t in tables]),
            beta=np.array([ch.beta for ch in channels]),
            gamma=np.array([ch.gamma for ch in channels]),
            y_hold=ydd * dt**2 / 8.0 + float(output_error),
            y_max=float(radius) * float(cert.composite.dual(cert.plant.c0)),
            u_max=cert.u_max,
        )
        for arr in (model.weights, model.tail, model.beta, model.gamma):
            arr.setflags(write=False)
        return model

    @property
    def horizon(self) -> int:
        """``K``, the periods in the table."""
        return int(self.weights.shape[1])

    @property
    def signal_max(self) -> np.ndarray:
        """``|β_c| ū + |γ_c| Y``: the largest ``S_c`` for an admissible force."""
        return np.abs(self.beta) * self.u_max + np.abs(self.gamma) * self.y_max

    @property
    def limit(self) -> float:
        """``sup R`` over admissible forces: what a drift at this rate can cost at most."""
        return float(((self.weights.sum(axis=1) + self.tail) * self.signal_max).sum())


class DriftBound:
    """The remainder ``R_k ≥ ‖r(kh)‖_c`` for a batch of envs, streamed from ``u`` and ``y``.

    Per env a ring buffer of the ``K`` latest per-period signal bounds ``S_c`` and the running
    maximum of the older ones. The buffer is ``2K`` long and every value is written twice, so
    the ``K`` latest always lie in one contiguous window, newest first.

    Use: :meth:`reset` with the envs that start an episode (``R = 0`` there, as ``r(0) = 0``);
    after each period :meth:`update` with the force held and the two samples of ``y``, which
    returns ``R_k``. Then ``B̂ + R_k`` bounds ``B`` (module docstring).

    :param model: the precomputed tables (:class:`DriftModel`).
    :param num_envs: batch size ``N``.
    :raises ShieldConfigError: when ``num_envs < 1``.
    """

    def __init__(self, model: DriftModel, num_envs: int = 1) -> None:
        if int(num_envs) < 1:
            raise ShieldConfigError(f"num_envs must be >= 1, got {num_envs!r}")
        self.model = model
        self.num_envs = int(num_envs)
        C, K = model.weights.shape
        self._K = K
        # (C, 2K, N): a step writes two contiguous rows, and the window is one block
        self._buf = np.zeros((C, 2 * K, self.num_envs))
        self._old = np.zeros((C, self.num_envs))
        self._pos = 0
        self._w = model.weights
        self._beta, self._gamma = model.beta[:, None], model.gamma[:, None]
        self._abs_beta, self._abs_gamma = np.abs(self._beta), np.abs(self._gamma)
        self.remainder = np.zeros(self.num_envs)

    @classmethod
    def build(
        cls,
        certificate: Certificate,
        dt: float,
        rate_bound: float | np.ndarray,
        *,
        num_envs: int = 1,
        **options: float | int | None,
    ) -> DriftBound:
        """:meth:`DriftModel.build`, then a batch of ``num_envs`` envs.

        :param certificate: the certificate enforced.
        :param dt: control period (s).
        :param rate_bound: see :func:`drift_channels`.
        :param num_envs: batch size.
        :param options: ``radius``, ``output_error``, ``horizon``, ``parts`` of
            :meth:`DriftModel.build`.
        """
        return cls(DriftModel.build(certificate, dt, rate_bound, **options), num_envs)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the past of the envs in ``mask`` (all if None): ``r(0) = 0``.

        :param mask: boolean ``(N,)``, the envs that start a new episode.
        """
        sel = slice(None) if mask is None else mask
        self._buf[:, :, sel] = 0.0
        self._old[:, sel] = 0.0
        fresh = np.ones(self.num_envs, dtype=bool) if mask is None else mask
        self.remainder = np.where(fresh, 0.0, self.remainder)

    def update(self, u_applied: np.ndarray, y_k: np.ndarray, y_next: np.ndarray) -> np.ndarray:
        """Take in one period and return ``R_k`` at its end, ``(N,)`` (a new array).

        :param u_applied: the forces held over the period, ``(N,)``.
        :param y_k: the measured outputs at its start, ``(N,)``.
        :param y_next: at its end, ``(N,)``.
        :raises InvalidStateError: when an input is not finite (nothing is changed then).
        """
        m = self.model
        u = np.asarray(u_applied, dtype=float)
        bu = self._beta * u
        ends = np.maximum(
            np.abs(bu - self._gamma * np.asarray(y_k, dtype=float)),
            np.abs(bu - self._gamma * np.asarray(y_next, dtype=float)),
        )
        signal = np.minimum(
            ends + self._abs_gamma * m.y_hold,
            self._abs_beta * np.abs(u) + self._abs_gamma * m.y_max,
        )  # (C, N)
        if not np.isfinite(signal).all():
            raise InvalidStateError(
                "the drift bound needs finite u and y; got a NaN/inf in env(s) "
                f"{np.flatnonzero(~np.isfinite(signal).all(axis=0))}"
            )
        K, buf = self._K, self._buf
        pos = (self._pos - 1) % K  # the slot of the value that is K periods old now
        np.maximum(self._old, buf[:, pos], out=self._old)
        buf[:, pos] = signal
        buf[:, pos + K] = signal
        self._pos = pos
        window = buf[:, pos : pos + K]  # (C, K, N), newest first
        if len(window) == 1:  # one channel (the exoskeleton): one matrix-vector product
            recent = self._w[0] @ window[0]
        else:
            recent = np.einsum("ck,ckn->n", self._w, window)
        self.remainder = recent + m.tail @ self._old
        return self.remainder


__all__ = ["Channel", "DriftBound", "DriftModel", "drift_channels"]
