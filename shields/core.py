"""The hybrid shield (Fig. 2-3) for a batch of envs: estimator, barrier bound and mode switch.

Per env and per period, with the mode decided at sample ``k``:

1. the wrapper decides: in backup mode (``backup``), or when the proposal is not finite or
   exceeds ``ū``, apply ``u = k·y_k`` (:meth:`ShieldCore.backup_force`); otherwise pass it.
2. the env holds ``u`` for one period and returns ``y_{k+1}``.
3. :meth:`ShieldCore.observe`: update the filters (first-order hold on ``y``), compute ``B̂``
   (35) and switch with hysteresis: nominal → backup when ``B̂ ≥ B̄_eff``, backup → nominal
   when ``B̂ ≤ B_eff`` (thresholds of :mod:`shields.margin`).

Every env starts in backup mode: with ``θ(0) = 0``, ``B̂(0) = ε̄0 − 1``, which is 0 for the
default "starts inside Ω_c" bound, so control is handed over once ``e^{−αt}`` has decayed.

Why it is safe: at a nominal sample ``B ≤ B̂ < B̄_eff ≤ −m`` so ``‖x‖_c < 1 − m`` and the period
ends inside ``Ω_c`` (the rise margin ``m``); the held backup keeps ``Ω_c`` invariant. By
induction the state never leaves ``Ω_c``, hence never violates ``X`` or ``U``.
"""

from __future__ import annotations

import numpy as np

from shields.certificate import Certificate
from shields.errors import InvalidStateError, ShieldConfigError
from shields.estimator import BatchEstimator, EstimatorModel
from shields.margin import GrowthBounds, SampledDataMargin, sampled_data_margin


class ShieldCore:
    """Batched shield state and logic, shared by the single and the vector wrapper.

    :param certificate: the certificate enforced.
    :param dt: control period (s).
    :param u_max: actuator limit of the env; nominal proposals beyond the certificate's ``ū``
        are treated as unsafe.
    :param num_envs: batch size.
    :param b_upper: ``B̄`` (paper: −0.01).
    :param b_lower: ``B_`` (paper: −0.02).
    :param eps0_bound: ``ε̄0 ≥ ‖x(0)‖_c`` (1: "the system starts inside Ω_c").
    :param growth: precomputed growth bounds of the certificate (computed if omitted).
    :param always_backup: apply the backup every step (the paper's experiment (a)); the
        estimator and ``B̂`` run as usual.
    :param output_error: ``ε_y``, a bound on ``|y_measured − y|`` (sensor error, rounding).
    """

    def __init__(
        self,
        certificate: Certificate,
        dt: float,
        *,
        u_max: float,
        num_envs: int = 1,
        b_upper: float = -0.01,
        b_lower: float = -0.02,
        eps0_bound: float = 1.0,
        growth: GrowthBounds | None = None,
        always_backup: bool = False,
        output_error: float = 0.0,
    ) -> None:
        if not np.isfinite(u_max) or u_max <= 0.0:
            raise ShieldConfigError(f"u_max must be finite and > 0, got {u_max!r}")
        if certificate.u_max > u_max * (1.0 + 1e-12):
            raise ShieldConfigError(
                f"the certificate's backup needs |u| up to {certificate.u_max}, but the env's "
                f"actuator limit is u_max={u_max}"
            )
        self.certificate = certificate
        self.dt = float(dt)
        self.model = EstimatorModel.build(
            certificate, dt, eps0_bound=eps0_bound, output_error=output_error
        )
        self.margin: SampledDataMargin = sampled_data_margin(
            certificate,
            dt,
            b_upper=b_upper,
            b_lower=b_lower,
            foh_limit=self.model.foh_bound_limit,
            output_error=output_error,
            growth=growth,
        )
        self.estimator = BatchEstimator(self.model, num_envs)
        self.num_envs = self.estimator.num_envs
        self.always_backup = bool(always_backup)
        self._k = certificate.k
        self._u_lim = certificate.u_max
        self.y = np.zeros(self.num_envs)
        self.b_hat = np.zeros(self.num_envs)
        self.backup = np.ones(self.num_envs, dtype=bool)

    def reset(self, y0: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Start the envs in ``mask`` (all if None) afresh with first measurement ``y0``."""
        y0 = np.broadcast_to(np.asarray(y0, dtype=float), self.y.shape)
        if not np.all(np.isfinite(y0 if mask is None else y0[mask])):
            raise InvalidStateError(f"the first measured output y0 is not finite: {y0}")
        self.estimator.reset(mask)
        b_hat = self.estimator.barrier_bound()
        if mask is None:
            self.y[:] = y0
            self.backup[:] = True
            self.b_hat[:] = b_hat
        else:
            self.y[mask] = y0[mask]
            self.backup[mask] = True
            self.b_hat[mask] = b_hat[mask]
        self._switch()

    def backup_force(self) -> np.ndarray:
        """The backup ``u = k·y_k`` (within ``ū``) for every env at the latest sample."""
        return np.clip(self._k * self.y, -self._u_lim, self._u_lim)

    def observe(self, u_applied: np.ndarray, y_next: np.ndarray) -> np.ndarray:
        """Advance the estimator with what was applied and measured; return the new ``B̂``.

        :raises InvalidStateError: when a measured output is not finite (the state is kept).
        """
        if not np.isfinite(y_next).all():
            raise InvalidStateError(
                f"measured output y is not finite in env(s) {np.flatnonzero(~np.isfinite(y_next))}"
                f": {y_next[~np.isfinite(y_next)]}"
            )
        self.estimator.update(self.y, y_next, u_applied)
        self.y[:] = y_next
        self.b_hat = self.estimator.barrier_bound()
        self._switch()
        return self.b_hat

    def _switch(self) -> None:
        m = self.margin
        self.backup = np.where(self.backup, self.b_hat > m.b_lower, self.b_hat >= m.b_upper)
