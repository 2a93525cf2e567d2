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

The core is written once in lane arithmetic (:mod:`shields.lanes`): for ``num_envs=None`` its
state is Python floats and bools (one env, where numpy's per-call overhead would dominate), for
a batch ``(num_envs,)`` arrays; both run the same rules. Both Gymnasium wrappers
(:mod:`shields.wrapper`) are thin adapters over it: the switch rule, the reset and the step
counter exist only here, the filter update and ``B̂`` only in :mod:`shields.estimator`, and the
``info["shield"]`` schema (:data:`INFO_KEYS`) only in :mod:`shields.report`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shields.actions import admissible_actions
from shields.drift import DriftBound, DriftModel
from shields.errors import InvalidStateError, ShieldConfigError
from shields.estimator import Estimator, EstimatorModel
from shields.interface import LinearActionMap
from shields.lane_constants import in_kinds
from shields.lanes import (
    Lane,
    all_finite,
    anywhere,
    clip,
    everywhere,
    finite,
    lane_like,
    negate,
    rounded,
    select,
    where,
    zeros,
)
from shields.margin import SampledDataMargin
from shields.monitor import ConsistencyMonitor, MonitorModel, start_check
from shields.report import INFO_KEYS, Decision, reset_report, step_report

__all__ = ["INFO_KEYS", "Decision", "ShieldCore"]


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


class ShieldCore:
    """The shield's state and logic for one env (``num_envs=None``, Python floats) or a batch.

    Built by :func:`shields.configure.build_core` from the env's interface and the
    :class:`shields.configure.ShieldSettings`; the period, the certificate and the output
    error enter through ``model``, the thresholds and the band through ``margin``.

    :param model: the estimator's precomputed model (certificate, period ``h``, ``ε̄0``).
    :param margin: the sampled-data thresholds and band for that model
        (:func:`shields.margin.sampled_data_margin`).
    :param u_max: actuator limit of the env; the certificate's backup must stay within it.
    :param num_envs: batch size, or None for one env in Python floats.
    :param always_backup: apply the backup every step (the paper's experiment (a)); the
        estimator and ``B̂`` run as usual.
    :param action_map: action ↔ force ``u`` (default: the action is the force).
    :param action_bounds: ``(low, high)`` of the action box (default ``(−u_max, u_max)``).
    :param action_dtype: the env's action type; the backup is rounded to it before it is
        applied, so that the force the estimator sees is the one the env applies.
    :param on_inconsistency: what the consistency monitor (:mod:`shields.monitor`) does when
        the outputs contradict the model: ``"backup"`` (hold the env in backup for the rest of
        its episode), ``"raise"`` or ``"warn"``.
    :param drift: the remainder's tables for coefficients that drift at a bounded rate
        (:class:`shields.drift.DriftModel`, for the model's period): the switch then uses
        ``B̂ + R_k`` and the slab's radius widens by ``R_k``; None: constant coefficients.
    :raises ShieldConfigError: for an actuator limit that is not finite and positive, a
        certificate whose backup needs more force than it, a bad ``on_inconsistency``, or a
        drift model of another period.
    """

    def __init__(
        self,
        model: EstimatorModel,
        margin: SampledDataMargin,
        *,
        u_max: float,
        num_envs: int | None = None,
        always_backup: bool = False,
        action_map: LinearActionMap | None = None,
        action_bounds: tuple[float, float] | None = None,
        action_dtype: Any = np.float64,
        on_inconsistency: str = "backup",
        drift: DriftModel | None = None,
    ) -> None:
        certificate = model.cert
        if not np.isfinite(u_max) or u_max <= 0.0:
            raise ShieldConfigError(f"u_max must be finite and > 0, got {u_max!r}")
        if certificate.u_max > u_max * (1.0 + 1e-12):
            raise ShieldConfigError(
                f"the certificate's backup needs |u| up to {certificate.u_max}, but the env's "
                f"actuator limit is u_max={u_max}"
            )
        self.certificate = certificate
        self.model = model
        self.margin = margin
        self.estimator = Estimator(model, num_envs)
        self.num_envs = self.estimator.num_envs
        self.monitor = ConsistencyMonitor(
            MonitorModel.build(certificate, model.output_error, on_inconsistency), self.num_envs
        )
        if drift is not None and drift.h != model.h:
            raise ShieldConfigError(
                f"the drift model is for period {drift.h} s, the estimator's for {model.h} s"
            )
        self.drift = None if drift is None else DriftBound(drift, self.num_envs or 1)
        self.always_backup = bool(always_backup)
        self.action_map = action_map or LinearActionMap(1.0)
        low, high = action_bounds if action_bounds is not None else (-u_max, u_max)
        self.action_bounds = (float(low), float(high))
        self.action_dtype = np.dtype(action_dtype)
        self.admissible = admissible_actions(low, high, self.action_map, certificate.u_max)
        a_lo, a_hi = self.admissible
        ubar = certificate.u_max
        #: The index of this core's lane kind in a pair of shields.lane_constants.in_kinds.
        self._batch = num_envs is not None
        limits = (a_lo, a_hi, certificate.k, -ubar, ubar, *self.action_bounds)
        self._limits = in_kinds(limits)[self._batch]  # decide's numbers, in that kind
        # The lanes of the state: b_hat, backup and the counters are replaced, never written
        # in place, so that a report can hand them out without a copy.
        n = self.num_envs
        if n is None:
            self.y: Lane = 0.0
            self.b_hat: Lane = 0.0
            self.backup: Lane = True
            self.interventions: Lane = 0
            self.backup_steps: Lane = 0
            #: Every env: the backup of ``always_backup``, and the ``info["_shield"]`` mask.
            self.all_envs: Lane = True
            self._none: Lane = False
            self._margin: Lane = margin.rise
        else:
            self.y = np.zeros(n)
            self.b_hat = np.zeros(n)
            self.backup = np.ones(n, dtype=bool)
            self.interventions = np.zeros(n, dtype=np.int64)
            self.backup_steps = np.zeros(n, dtype=np.int64)
            self.all_envs = _frozen(np.ones(n, dtype=bool))
            self._none = _frozen(np.zeros(n, dtype=bool))
            self._margin = _frozen(np.full(n, margin.rise))
        #: ``R_k`` (:mod:`shields.drift`), 0 without drift: replaced, never written in place.
        self.remainder: Lane = zeros(self.y)

    @property
    def theta(self) -> np.ndarray:
        """The filter states ``θ``: ``(2n,)`` for one env, ``(num_envs, 2n)`` (a view)."""
        return self.estimator.theta

    @property
    def x_hat(self) -> np.ndarray:
        """The vertex estimates ``x̂_i`` (13) at the current sample (a new array):
        ``(n_vertices, n)`` for one env, ``(num_envs, n_vertices, n)`` for a batch."""
        return self.estimator.vertex_estimates().copy()

    @property
    def steps(self) -> Lane:
        """Periods since each env's reset (the estimator's one counter)."""
        return self.estimator.steps

    # -- the three steps of a period ---------------------------------------------------------
    def reset(
        self,
        y0: Lane,
        mask: np.ndarray | None = None,
        eps0: Lane | None = None,
        x0: np.ndarray | None = None,
    ) -> None:
        """Start the envs in ``mask`` (all if None) afresh with first measurement ``y0``, and
        check that output against the start the shield assumes (:func:`start_check`): ``x0``
        when the reset set it, else anywhere in the episode's ``ε̄0·Ω_c`` (the origin for an
        env that starts at rest, ``ε̄0 = 0``).

        :param y0: the first measured outputs (a float for one env; ``(num_envs,)`` or
            broadcastable for a batch).
        :param mask: boolean ``(num_envs,)``, the envs that start a new episode (a batch only).
        :param eps0: their bound ``ε̄0 ≥ ‖x(0)‖_c`` for this episode (default ``eps0_bound``),
            e.g. the norm of a start state the user set; see :meth:`Estimator.reset`.
        :param x0: the start state the reset set (``(n,)``, or ``(num_envs, n)``), if any.
        :raises InvalidStateError: when a first measurement (of an env in ``mask``) is not
            finite; nothing is changed then.
        :raises InconsistentDataError: with ``on_inconsistency="raise"``, when a first output
            contradicts the start (the env is reset and held in backup).
        """
        y0 = lane_like(y0, self.y)
        chosen = y0 if mask is None else y0[mask]
        if not everywhere(finite(chosen)):
            raise InvalidStateError(f"the first measured output y0 is not finite: {chosen}")
        est = self.estimator
        est.reset(mask, eps0)
        if self.drift is not None:
            self.drift.reset(mask)
            self.remainder = select(mask, 0.0, self.remainder)
        self.y = select(mask, y0, self.y)
        self.backup = self.backup | (self.all_envs if mask is None else mask)
        self.b_hat = select(mask, est.barrier_bound(self.y), self.b_hat)
        self.interventions = select(mask, 0, self.interventions)
        self.backup_steps = select(mask, 0, self.backup_steps)
        spread = est.eps0 if x0 is None else 0.0  # a start set is known exactly
        try:
            self.monitor.start(start_check(self.monitor.model, self.y, x0, spread), mask)
        finally:
            self._switch()

    def decide(self, proposed: Lane) -> Decision:
        """Pass each proposal, or replace it by the backup ``u = k·y_k`` (within ``ū``).

        With a backup band ``δ̄ > 0`` (:func:`shields.margin.backup_band`) a valid proposal in
        backup mode is clipped into ``[k·y_k − δ̄, k·y_k + δ̄]`` instead of replaced.

        When no env is in backup the proposals are sent as they came. Otherwise the wrappers
        send every action in the env's action type, so ``applied`` (and the force ``u`` the
        estimator sees) is rounded to it in every env, a passed proposal included; an env in
        backup whose proposal the rounding changed counts as overridden.

        :param proposed: the proposed actions as floats (one float, or ``(num_envs,)``); NaN
            marks a proposal that was not a number (see :func:`shields.actions.as_proposals`).
        """
        a_lo, a_hi, k, u_low, u_high, low, high = self._limits
        valid = (proposed >= a_lo) & (proposed <= a_hi)  # False for NaN
        backup = self.all_envs if self.always_backup else self.backup | negate(valid)
        amap = self.action_map
        u_proposed = amap.to_u(proposed)
        if not anywhere(backup):
            return Decision(proposed, valid, backup, proposed, u_proposed, self._none)
        force = clip(k * self.y, u_low, u_high)
        banded = self.margin.band > 0.0
        if banded:  # a valid proposal, clipped into the band around k·y_k
            # (and so within ū: a valid proposal's force and k·y_k both are)
            band = self.margin.numbers[self._batch][2]
            force = where(valid, clip(u_proposed, force - band, force + band), force)
        action = clip(amap.to_action(force), low, high)
        if banded:  # a proposal inside the band passes as it was sent
            action = where(valid & (force == u_proposed), proposed, action)
        # With a backup to send, the wrappers send the whole batch (or the one action) in the
        # env's action type: report, and feed the estimator, what the env then receives.
        applied = rounded(where(backup, action, proposed), self.action_dtype)
        u = amap.to_u(applied)
        overridden = backup & negate(valid & (u == u_proposed))  # NaN == NaN is False
        return Decision(proposed, valid, backup, applied, u, overridden)

    def observe(self, u_applied: Lane, y_next: Lane, counted: np.ndarray | None = None) -> Lane:
        """Advance the estimator (and the drift remainder) with what was applied and measured,
        check the new output against the model (:func:`output_check`), switch; return the new
        bound, ``B̂`` (35) (``B̂ + R_k`` under drift).

        :param u_applied: the forces held over the period.
        :param y_next: the measured outputs at the new sample.
        :param counted: the envs whose step was a real step (default all); the others (a
            vector env's autoreset step, whose output starts a new episode) are not checked.
        :raises InvalidStateError: when a measured output is not finite (the state is kept).
        :raises InconsistentDataError: with ``on_inconsistency="raise"``, when an output
            contradicts the model (the step is taken and the env held in backup).
        """
        y_next = lane_like(y_next, self.y)
        if not all_finite(y_next):
            ok = finite(y_next)
            where_ = "" if self.num_envs is None else f" in env(s) {np.flatnonzero(~ok)}"
            shown = y_next if self.num_envs is None else y_next[~ok]
            raise InvalidStateError(f"measured output y is not finite{where_}: {shown}")
        est = self.estimator
        est.update(self.y, y_next, u_applied)
        remainder = None
        if self.drift is not None:
            remainder = self._drift_update(u_applied, y_next)
        self.y = y_next
        self.b_hat = est.barrier_bound(self.y, remainder)
        try:
            self.monitor.record_output(
                est.last_estimates, self.y, est.last_radius, counted, est.last_consistent
            )
        finally:
            self._switch()
        return self.b_hat

    def _drift_update(self, u_applied: Lane, y_next: Lane) -> Lane:
        """``R_k`` at the new sample (:class:`shields.drift.DriftBound`, a batch of one for one
        env)."""
        if self.num_envs is None:
            one = np.array((u_applied, self.y, y_next), dtype=float)[:, None]
            self.remainder = float(self.drift.update(one[0], one[1], one[2])[0])
        else:
            self.remainder = self.drift.update(u_applied, self.y, y_next)
        return self.remainder

    def _switch(self) -> None:
        """The hysteresis of Fig. 3 with the sampled-data thresholds; an env whose outputs
        contradicted the model stays in backup (the monitor's hold)."""
        b_lower, b_upper, _ = self.margin.numbers[self._batch]
        switched = where(self.backup, self.b_hat > b_lower, self.b_hat >= b_upper)
        self.backup = switched | self.monitor.hold

    # -- reporting ---------------------------------------------------------------------------
    def report(
        self, decision: Decision, raw_reward: Any, counted: np.ndarray | None = None
    ) -> dict[str, Any]:
        """``info["shield"]`` (keys :data:`INFO_KEYS`) after a step, and count its decision.

        :param decision: what :meth:`decide` chose for the step.
        :param raw_reward: the env's rewards (a number, or ``(num_envs,)``); reported as a copy.
        :param counted: the envs whose step was a real step (default all); the others (a
            vector env's autoreset step) report neither activity nor an intervention.
        """
        active, overridden = decision.backup, decision.overridden
        if counted is not None:
            active, overridden = active & counted, overridden & counted
        self.interventions = self.interventions + overridden
        self.backup_steps = self.backup_steps + active
        return step_report(
            decision,
            negate(decision.valid),
            self.b_hat,
            self._margin,
            lane_like(raw_reward, self.y),
            self.interventions,
            self.backup_steps,
            self.steps,
            self._checked(),
            active,
            overridden,
        )

    def reset_report(self) -> dict[str, Any]:
        """``info["shield"]`` at a reset: the mode, ``B̂(0)``, the margin and the start's
        consistency check (no step yet)."""
        return reset_report(self.backup, self._none, self.b_hat, self._margin, self._checked())

    def _checked(self) -> tuple[Lane, Lane, Lane]:
        """``(consistent, episode_inconsistencies, drift_bound)`` for the reports."""
        mon = self.monitor
        return mon.consistent, mon.inconsistencies, self.remainder
