"""The hybrid shield (Fig. 2-3) for a batch of envs: decide, observe, switch, report.

Per env and per period, with the mode decided at sample ``k``:

1. :meth:`ShieldCore.decide`: in backup mode, or when the proposal is not a valid action (not
   finite, outside the action box, or mapped to a force beyond ``ū``), apply the backup
   ``u = k·y_k`` (within ``ū``, rounded to the env's action type and applied as sent);
   otherwise pass the proposal.
2. the env holds ``u`` for one period and returns ``y_{k+1}``.
3. :meth:`ShieldCore.observe`: update the filters (first-order hold on ``y``), compute ``B̂``
   (35) and switch with hysteresis: nominal → backup when ``B̂ ≥ B̄_eff``, backup → nominal
   when ``B̂ ≤ B_eff`` (thresholds of :mod:`shields.margin`).

An episode starts with ``θ(0) = 0``, so ``B̂(0) = ε̄0 − 1``: −1 for an env that starts at rest
(``ε̄0 = 0``, control is the learner's from the first step), 0 for the paper's "starts inside
``Ω_c``" (``ε̄0 = 1``: the backup acts until ``e^{−αt}`` has decayed).

Why it is safe: at a nominal sample ``B ≤ B̂ < B̄_eff ≤ −m`` so ``‖x‖_c < 1 − m`` and the period
ends inside ``Ω_c`` (the rise margin ``m``); the held backup keeps ``Ω_c`` invariant. By
induction the state never leaves ``Ω_c``, hence never violates ``X`` or ``U``.

Both Gymnasium wrappers (:mod:`shields.wrapper`) are thin adapters over this one core, for one
env or many: the switch rule, the reset and the offsets of ``B̂`` exist only here, and the
``info["shield"]`` schema (:data:`INFO_KEYS`) only in :mod:`shields.report`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shields.actions import admissible_actions
from shields.certificate import Certificate
from shields.errors import InvalidStateError, ShieldConfigError
from shields.estimator import BatchEstimator, EstimatorModel, offset_tables
from shields.interface import LinearActionMap
from shields.margin import GrowthBounds, SampledDataMargin, sampled_data_margin
from shields.report import INFO_KEYS, Decision, reset_report, step_report
from shields.slab import largest_on_slab

__all__ = ["INFO_KEYS", "Decision", "ShieldCore", "SingleShieldCore"]

#: Vertices from which the one-env twin takes the largest norm by bounds (see above).
_PRUNE_VERTICES = 4


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


class ShieldCore:
    """Batched shield state and logic, shared by the single and the vector wrapper.

    :param certificate: the certificate enforced.
    :param dt: control period (s).
    :param u_max: actuator limit of the env; the certificate's backup must stay within it.
    :param num_envs: batch size.
    :param b_upper: ``B̄`` (paper: −0.01).
    :param b_lower: ``B_`` (paper: −0.02).
    :param eps0_bound: ``ε̄0 ≥ ‖x(0)‖_c`` (1: "the system starts inside Ω_c").
    :param growth: precomputed growth bounds of the certificate (computed if omitted).
    :param always_backup: apply the backup every step (the paper's experiment (a)); the
        estimator and ``B̂`` run as usual.
    :param output_error: ``ε_y``, a bound on ``|y_measured − y|`` (sensor error, rounding).
    :param action_map: action ↔ force ``u`` (default: the action is the force).
    :param action_bounds: ``(low, high)`` of the action box (default ``(−u_max, u_max)``).
    :param action_dtype: the env's action type; the backup is rounded to it before it is
        applied, so that the force the estimator sees is the one the env applies.
    :param band_rate: ``r < 0``: in backup mode let valid proposals pass clipped into the band
        that keeps the boundary rate ``σ ≤ r`` (:func:`shields.margin.backup_band`); None: the
        paper's backup ``u = k·y_k``.
    :param output_slab: narrow the vertices' hull by the measured output
        (:mod:`shields.estimator`); None: for plants with few vertices.
    :raises ShieldConfigError: if ``u_max`` is not finite and > 0, or is below what the
        certificate's backup needs.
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
        action_map: LinearActionMap | None = None,
        action_bounds: tuple[float, float] | None = None,
        action_dtype: Any = np.float64,
        band_rate: float | None = None,
        output_slab: bool | None = None,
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
            certificate,
            dt,
            eps0_bound=eps0_bound,
            output_error=output_error,
            output_slab=output_slab,
        )
        self.margin: SampledDataMargin = sampled_data_margin(
            certificate,
            dt,
            b_upper=b_upper,
            b_lower=b_lower,
            foh_limit=self.model.foh_bound_limit,
            output_error=output_error,
            growth=growth,
            band_rate=band_rate,
        )
        self.estimator = BatchEstimator(self.model, num_envs)
        self.num_envs = self.estimator.num_envs
        self.always_backup = bool(always_backup)
        self.action_map = action_map or LinearActionMap(1.0)
        low, high = action_bounds if action_bounds is not None else (-u_max, u_max)
        self.action_bounds = (float(low), float(high))
        self.action_dtype = np.dtype(action_dtype)
        self.admissible = admissible_actions(low, high, self.action_map, certificate.u_max)
        n = self.num_envs
        self.y = np.zeros(n)
        # b_hat, backup and the counters are replaced, never written in place, so that a
        # report can hand them out without a copy.
        self.b_hat = np.zeros(n)
        self.backup = np.ones(n, dtype=bool)
        #: Per-episode counters: interventions, backup steps, steps.
        self.interventions = np.zeros(n, dtype=np.int64)
        self.backup_steps = np.zeros(n, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        #: Every env (read-only): the backup of ``always_backup``, and the ``info["_shield"]`` mask.
        self.all_envs = _frozen(np.ones(n, dtype=bool))
        self._none = _frozen(np.zeros(n, dtype=bool))
        self._margin = _frozen(np.full(n, self.margin.rise))

    @property
    def theta(self) -> np.ndarray:
        """The filter states ``θ``, ``(num_envs, 2n)`` (a view)."""
        return self.estimator.theta

    # -- the three steps of a period ---------------------------------------------------------
    def reset(
        self,
        y0: np.ndarray,
        mask: np.ndarray | None = None,
        eps0: np.ndarray | float | None = None,
    ) -> None:
        """Start the envs in ``mask`` (all if None) afresh with first measurement ``y0``.

        :param y0: the first measured outputs, shape ``(num_envs,)`` (or broadcastable).
        :param mask: boolean ``(num_envs,)``, the envs that start a new episode.
        :param eps0: their bound ``ε̄0 ≥ ‖x(0)‖_c`` for this episode (default ``eps0_bound``),
            e.g. the norm of a start state the user set; see :meth:`BatchEstimator.reset`.
        :raises InvalidStateError: when a first measurement (of an env in ``mask``) is not
            finite; nothing is changed then.
        """
        sel = slice(None) if mask is None else mask
        y0 = np.broadcast_to(np.asarray(y0, dtype=float), self.y.shape)
        if not np.all(np.isfinite(y0[sel])):
            raise InvalidStateError(f"the first measured output y0 is not finite: {y0[sel]}")
        self.estimator.reset(mask, eps0)
        self.y[sel] = y0[sel]
        fresh = self.all_envs if mask is None else mask
        self.backup = self.backup | fresh
        self.b_hat = np.where(fresh, self.estimator.barrier_bound(self.y), self.b_hat)
        self.interventions = np.where(fresh, 0, self.interventions)
        self.backup_steps = np.where(fresh, 0, self.backup_steps)
        self.steps = np.where(fresh, 0, self.steps)
        self._switch()

    def decide(self, proposed: np.ndarray) -> Decision:
        """Pass each proposal, or replace it by the backup ``u = k·y_k`` (within ``ū``).

        With a backup band ``δ̄ > 0`` (:func:`shields.margin.backup_band`) a valid proposal in
        backup mode is clipped into ``[k·y_k − δ̄, k·y_k + δ̄]`` instead of replaced.

        :param proposed: the proposed actions as floats, shape ``(num_envs,)``; NaN marks a
            proposal that was not a number (see :func:`shields.actions.as_proposals`).
        """
        a_lo, a_hi = self.admissible
        valid = (proposed >= a_lo) & (proposed <= a_hi)  # False for NaN
        # on bools, valid <= backup is backup | ~valid, in one call
        backup = self.all_envs if self.always_backup else np.less_equal(valid, self.backup)
        amap = self.action_map
        u_proposed = amap.to_u(proposed)
        if not backup.any():
            return Decision(proposed, valid, backup, proposed, u_proposed, self._none)
        # The backup is sent in the env's action type and applied as sent.
        # np.minimum/np.maximum: np.clip's Python wrapper costs more than the clipping here.
        cert, (low, high) = self.certificate, self.action_bounds
        force = np.minimum(np.maximum(cert.k * self.y, -cert.u_max), cert.u_max)
        band = self.margin.band
        if band > 0.0:  # a valid proposal, clipped into the band around k·y_k
            # (and so within ū: a valid proposal's force and k·y_k both are)
            lo, hi = force - band, force + band
            force = np.where(valid, np.minimum(np.maximum(u_proposed, lo), hi), force)
        action = np.minimum(np.maximum(amap.to_action(force), low), high)
        action = action.astype(self.action_dtype).astype(float)
        if band > 0.0:  # a proposal inside the band passes as it was sent
            action = np.where(valid & (force == u_proposed), proposed, action)
        applied = np.where(backup, action, proposed)
        u = np.where(backup, amap.to_u(action), u_proposed)
        # backup & ~(valid & u == u_proposed), as a > b is a & ~b on bools; NaN == NaN is False
        overridden = np.greater(backup, valid & (u == u_proposed))
        return Decision(proposed, valid, backup, applied, u, overridden)

    def observe(self, u_applied: np.ndarray, y_next: np.ndarray) -> np.ndarray:
        """Advance the estimator with what was applied and measured; return the new ``B̂``.

        :param u_applied: the forces held over the period, shape ``(num_envs,)``.
        :param y_next: the measured outputs at the new sample, shape ``(num_envs,)``.
        :raises InvalidStateError: when a measured output is not finite (the state is kept).
        """
        if not np.isfinite(y_next).all():
            bad = ~np.isfinite(y_next)
            raise InvalidStateError(
                f"measured output y is not finite in env(s) {np.flatnonzero(bad)}: {y_next[bad]}"
            )
        self.estimator.update(self.y, y_next, u_applied)
        self.y[:] = y_next
        self.b_hat = self.estimator.barrier_bound(self.y)
        self._switch()
        return self.b_hat

    def _switch(self) -> None:
        """The hysteresis of Fig. 3 with the sampled-data thresholds."""
        m = self.margin
        self.backup = np.where(self.backup, self.b_hat > m.b_lower, self.b_hat >= m.b_upper)

    # -- reporting ---------------------------------------------------------------------------
    def report(self, decision: Decision, raw_reward: Any, counted: np.ndarray | None = None):
        """``info["shield"]`` (keys :data:`INFO_KEYS`, arrays) after a step, and count it.

        :param decision: what :meth:`decide` chose for the step.
        :param raw_reward: the env's rewards, shape ``(num_envs,)``.
        :param counted: the envs whose step was a real step (default all); the others (a
            vector env's autoreset step) report neither activity nor an intervention.
        """
        active, overridden = decision.backup, decision.overridden
        if counted is not None:
            active, overridden = active & counted, overridden & counted
        self.interventions = self.interventions + overridden
        self.backup_steps = self.backup_steps + active
        self.steps = self.steps + (1 if counted is None else counted)
        return step_report(
            decision,
            ~decision.valid,
            self.b_hat,
            self._margin,
            np.asarray(raw_reward, dtype=float),
            self.interventions,
            self.backup_steps,
            self.steps,
            active,
            overridden,
        )

    def reset_report(self) -> dict[str, np.ndarray]:
        """``info["shield"]`` at a reset: the mode, ``B̂(0)`` and the margin (no step yet)."""
        return reset_report(self.backup, self._none, self.b_hat, self._margin)


class SingleShieldCore:
    """:class:`ShieldCore` for one env, in Python floats: the same rules, written for ``N = 1``.

    A batch of one pays numpy's per-call overhead some 25 times a step, more than the
    arithmetic itself, so the single-env wrapper uses this twin. It is built from a batched
    core of one env (model, margin, admissible interval and offsets are that core's) and
    repeats only the per-step arithmetic of :meth:`ShieldCore.decide`, :meth:`ShieldCore.observe`
    (the filter update ``θ ← [Φ G]·[θ; y_k; y_{k+1}; u_k]`` and ``x̂_i = M_i θ`` of
    :mod:`shields.estimator`) and :meth:`ShieldCore.report`, on floats. ``tests/shields/
    test_logic.py`` checks that both give the same decisions, ``B̂`` and reports.

    :param core: a batched core with ``num_envs = 1``.
    :raises ShieldConfigError: if ``core`` is not a core of one env.
    """

    def __init__(self, core: ShieldCore) -> None:
        if core.num_envs != 1:
            raise ShieldConfigError(
                f"SingleShieldCore needs a core of one env, got {core.num_envs}"
            )
        self.batched = core
        self.certificate, self.model, self.margin = core.certificate, core.model, core.margin
        self.always_backup = core.always_backup
        self.action_dtype = core.action_dtype
        est = core.estimator
        # The estimator's matrices, for one row: [θ | y_k | y_{k+1} | u_k] -> θ -> x̂.
        self._step = self.model.step_matrix
        self._M = self.model.M
        self._n2 = self._step.shape[0]
        self._inp = np.zeros(self._step.shape[1])
        self._theta = np.zeros(self._n2)
        self._xhat_shape = (self._M.shape[0] // self.model.n, self.model.n)
        self._norms = np.zeros(self._xhat_shape[0])
        # With many vertices, CompositeNorm.largest (bounds first, few exact norms) pays; with
        # two, its bounds cost more than both norms.
        self._prune = self._xhat_shape[0] >= _PRUNE_VERTICES
        self._decays, self._holds = (table.tolist() for table in offset_tables(self.model))
        self._slab = est.slab
        self._eps0 = self.model.eps0_bound
        self.steps = 0
        self.y = 0.0
        self.b_hat = 0.0
        self.backup = True
        self.interventions = self.backup_steps = 0

    @property
    def theta(self) -> np.ndarray:
        """The filter state ``θ``, ``(2n,)`` (a copy)."""
        return self._inp[: self._n2].copy()

    def reset(self, y0: float, eps0: float | None = None) -> None:
        """Start afresh with first measurement ``y0`` (see :meth:`ShieldCore.reset`).

        :param y0: the first measured output.
        :param eps0: this episode's bound ``ε̄0 ≥ ‖x(0)‖_c`` (default ``eps0_bound``).
        :raises InvalidStateError: if ``y0`` is not finite.
        :raises ShieldConfigError: if ``eps0`` is outside ``[0, eps0_max]``.
        """
        if not math.isfinite(y0):
            raise InvalidStateError(f"the first measured output y0 is not finite: {y0}")
        eps0 = self.model.eps0_bound if eps0 is None else float(eps0)
        if not 0.0 <= eps0 <= self.model.eps0_max:
            raise ShieldConfigError(f"eps0 must lie in [0, {self.model.eps0_max}], got {eps0!r}")
        self._eps0 = eps0
        self._inp[:] = 0.0
        self.y, self.steps, self.backup = float(y0), 0, True
        self.interventions = self.backup_steps = 0
        self.b_hat = self._barrier_bound()
        self._switch()

    def decide(self, proposed: float) -> Decision:
        """See :meth:`ShieldCore.decide`.

        :param proposed: the proposal as one float (NaN: not a number).
        """
        core = self.batched
        a_lo, a_hi = core.admissible
        valid = a_lo <= proposed <= a_hi  # False for NaN
        backup = self.always_backup or self.backup or not valid
        amap = core.action_map
        u_proposed = amap.to_u(proposed)
        if not backup:
            return Decision(proposed, valid, False, proposed, u_proposed, False)
        cert = self.certificate
        force = min(max(cert.k * self.y, -cert.u_max), cert.u_max)
        band = self.margin.band
        if band > 0.0 and valid:
            force = min(max(u_proposed, force - band), force + band)
            if force == u_proposed:
                return Decision(proposed, valid, True, proposed, u_proposed, False)
        low, high = core.action_bounds
        applied = float(self.action_dtype.type(min(max(amap.to_action(force), low), high)))
        u = amap.to_u(applied)
        return Decision(proposed, valid, True, applied, u, not (valid and u == u_proposed))

    def observe(self, u_applied: float, y_next: float) -> float:
        """See :meth:`ShieldCore.observe`.

        :param u_applied: the force held over the period.
        :param y_next: the measured output at the new sample.
        :raises InvalidStateError: if the measured output is not finite.
        """
        if not math.isfinite(y_next):
            raise InvalidStateError(f"measured output y is not finite in env(s) [0]: {y_next}")
        inp, n2 = self._inp, self._n2
        inp[n2] = self.y
        inp[n2 + 1] = y_next
        inp[n2 + 2] = u_applied
        np.dot(self._step, inp, out=self._theta)
        inp[:n2] = self._theta
        self.y = float(y_next)
        self.steps += 1
        self.b_hat = self._barrier_bound()
        self._switch()
        return self.b_hat

    def _barrier_bound(self) -> float:
        xhat = (self._M @ self._inp[: self._n2]).reshape(self._xhat_shape)
        k = min(self.steps, len(self._decays) - 1)
        initial, hold = self._eps0 * self._decays[k], self._holds[k]
        worst = None
        if self._slab is not None:
            radius = initial + hold + 1.0
            worst = largest_on_slab(xhat, self.y, radius, self._slab, self.certificate.composite)
        if worst is None:
            worst = self._vertex_max(xhat)
        return worst + initial + hold

    def _vertex_max(self, xhat: np.ndarray) -> float:
        composite = self.certificate.composite
        if self._prune:  # only the largest vertex estimate matters (35)
            return composite.largest(xhat)
        return max(composite.into(xhat, self._norms).tolist())

    def _switch(self) -> None:
        m = self.margin
        self.backup = self.b_hat > m.b_lower if self.backup else self.b_hat >= m.b_upper

    def report(self, decision: Decision, raw_reward: Any) -> dict[str, Any]:
        """See :meth:`ShieldCore.report`: the same keys, as Python scalars.

        :param decision: what :meth:`decide` chose for the step.
        :param raw_reward: the env's reward.
        """
        self.interventions += decision.overridden
        self.backup_steps += decision.backup
        return step_report(
            decision,
            not decision.valid,
            self.b_hat,
            self.margin.rise,
            float(raw_reward),
            self.interventions,
            self.backup_steps,
            self.steps,
        )

    def reset_report(self) -> dict[str, Any]:
        """See :meth:`ShieldCore.reset_report`."""
        return reset_report(self.backup, False, self.b_hat, self.margin.rise)
