"""The run-time consistency monitor: do the measured outputs agree with the certified model?

The shield's guarantee rests on assumptions it cannot see directly: the plant's coefficients
lie in the polytope and stay constant, the actions reach the plant through the declared map,
the episode starts where the env declares. Each of them implies something about the measured
outputs, which the shield does see, and the monitor checks exactly that, per env:

- **the first output** must match the declared start within the output error bound ``ε_y``
  (the one the shield already uses, ``output_error``): an env that starts at rest must give
  ``|y0| ≤ ε_y``; a start ``x0`` set through the reset option ``|y0 − c0·x0| ≤ ε_y``; a start
  anywhere in ``ε̄0·Ω_c`` ``|y0| ≤ ρ ε̄0 + ε_y`` (``ρ = max_{‖η‖_c ≤ 1} |c0 η|``);
- **each new output** must be consistent with the model: by the argument of
  :mod:`shields.slab`, inside the guarantee ``|c0 Σ λ_i x̂_i − y| ≤ ρ r_k + ε_y`` for the true
  coefficients' convex weights ``λ``, so the slab of half-width ``w = ρ r_k + ε_y`` around the
  measured ``y`` must meet the hull of the vertex estimates (:func:`shields.slab.meets_hull`,
  the very test after which :func:`shields.slab.slab_max` falls back to (35)).

Both are the same rule, "the output lies in the hull's outputs widened by ``w``" (the first
output's hull is the one point ``c0·x0``), both hold whenever the assumptions do, so inside
the guarantee the monitor never flags (``tests/shields/test_monitor.py`` counts the flags over
many episodes against the true plant): a monitor that cries wolf would force the backup for
nothing. Outside, it flags when the outputs show it, not always: a data set can be
consistent with a model that is false (a stiffness that moves inside the interval, say).

What happens then is ``on_inconsistency`` (:data:`ON_INCONSISTENCY`):

- ``"backup"`` (the default): the env stays in backup for the rest of its episode (the
  backup is the certified controller; with the model false this is the best effort left);
- ``"raise"``: :class:`shields.errors.InconsistentDataError`, naming the check and values
  (the env is also held in backup, should the caller go on);
- ``"warn"``: a :class:`shields.errors.InconsistentDataWarning` once per episode and env.

Everything is written for a batch over a leading env axis and for one env in Python floats
(lane arithmetic, :mod:`shields.lanes`): :func:`start_check` and :func:`output_check` are pure
functions; :class:`ConsistencyMonitor` keeps the per-episode flags.
:class:`shields.logic.ShieldCore` runs them every reset and step (no solver: a few products
and comparisons) and reports them in ``info["shield"]``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from shields.certificate import Certificate
from shields.errors import InconsistentDataError, InconsistentDataWarning, ShieldConfigError
from shields.lane_algebra import dot
from shields.lanes import Lane, anywhere, as_flag, everywhere, falses, int_zeros, negate, select
from shields.slab import SlabModel, meets_hull

#: The values of ``on_inconsistency``.
ON_INCONSISTENCY = ("backup", "raise", "warn")

#: The keys the monitor adds to ``info["shield"]``.
MONITOR_KEYS = ("consistent", "episode_inconsistencies")


def check_on_inconsistency(value: Any) -> str:
    """Validate ``on_inconsistency``.

    :param value: the option as given.
    :return: it, one of :data:`ON_INCONSISTENCY`.
    :raises ShieldConfigError: for anything else.
    """
    if not isinstance(value, str) or value not in ON_INCONSISTENCY:
        raise ShieldConfigError(
            f"on_inconsistency must be one of {', '.join(map(repr, ON_INCONSISTENCY))}, "
            f"got {value!r}"
        )
    return value


@dataclass(frozen=True)
class MonitorModel:
    """What the monitor needs, precomputed.

    :param slab: the slab's numbers: ``c0``, ``ρ`` and the half-width offset ``ε_y`` (plus
        rounding slack), from :class:`shields.slab.SlabModel`.
    :param c0: the output row ``(n,)``.
    :param on_inconsistency: what to do on a flag (:data:`ON_INCONSISTENCY`).
    :param first_coordinate: ``c0 = e_1`` (observable canonical form (4)-(5)): the output of a
        vertex estimate is its first coordinate, read without a product.
    """

    slab: SlabModel
    c0: np.ndarray
    on_inconsistency: str = "backup"
    first_coordinate: bool = False

    @classmethod
    def build(
        cls, cert: Certificate, output_error: float, on_inconsistency: str = "backup"
    ) -> MonitorModel:
        """For a certificate and the output error bound the shield uses.

        :param cert: the certificate enforced.
        :param output_error: ``ε_y``, the bound on ``|y_measured − y|``.
        :param on_inconsistency: one of :data:`ON_INCONSISTENCY`.
        :raises ShieldConfigError: for a bad ``on_inconsistency`` or ``output_error``.
        """
        check_on_inconsistency(on_inconsistency)
        if not np.isfinite(output_error) or output_error < 0.0:
            raise ShieldConfigError(f"output_error must be finite and >= 0, got {output_error!r}")
        c0 = np.array(cert.plant.c0, dtype=float)
        c0.setflags(write=False)
        first = bool(c0[0] == 1.0 and not c0[1:].any())
        return cls(SlabModel.build(cert, output_error), c0, on_inconsistency, first)


class Check(NamedTuple):
    """One check over a batch (arrays ``(N,)``) or one env (floats): where it passed, and what
    it compared.

    :param name: ``"first output"`` or ``"output slab"``.
    :param ok: True where the output is consistent (a bool lane).
    :param y: the measured outputs.
    :param s_min: the smallest output of the hull.
    :param s_max: the largest.
    :param w: the slab's half-width.
    """

    name: str
    ok: Lane
    y: Lane
    s_min: Lane
    s_max: Lane
    w: Lane

    @property
    def lo(self) -> np.ndarray:
        """The smallest output the model allows, ``s_min − w`` (an array ``(N,)``, ``(1,)`` for
        one env)."""
        return np.broadcast_to(np.atleast_1d(self.s_min - self.w), np.atleast_1d(self.ok).shape)

    @property
    def hi(self) -> np.ndarray:
        """The largest output the model allows, ``s_max + w`` (as :attr:`lo`)."""
        return np.broadcast_to(np.atleast_1d(self.s_max + self.w), np.atleast_1d(self.ok).shape)


def _check(name: str, s_min: Lane, s_max: Lane, y: Lane, w: Lane) -> Check:
    return Check(name, as_flag(meets_hull(s_min, s_max, y, w)), y, s_min, s_max, w)


def start_check(
    model: MonitorModel, y0: Lane, x0: np.ndarray | None = None, spread: Lane = 0.0
) -> Check:
    """Does the first output match the declared start ``x(0) ∈ x0 + spread·Ω_c``?

    :param model: the monitor's model.
    :param y0: the first measured outputs: ``(N,)``, or a float for one env (lane arithmetic).
    :param x0: the declared start ``(N, n)`` (or ``(n,)`` for all): the state set through the
        reset option; None: the origin (an env that starts at rest, or "anywhere in Ω_c").
    :param spread: ``(N,)`` or a number: 0 for a known start (at rest, or set), ``ε̄0`` for a
        start anywhere in ``ε̄0·Ω_c``.
    """
    if y0.__class__ is float:  # one env, in floats
        y_start = 0.0 if x0 is None else dot(model.slab.c0_list, np.ravel(x0).tolist())
        w = model.slab.half_width(float(spread))
        return _check("first output", y_start, y_start, y0, w)
    y0 = np.asarray(y0, dtype=float)
    y_start = np.zeros_like(y0) if x0 is None else np.asarray(x0, dtype=float) @ model.c0
    y_start = np.broadcast_to(y_start, y0.shape)
    w = model.slab.half_width(np.asarray(spread, dtype=float))
    return _check("first output", y_start, y_start, y0, w)


def output_check(model: MonitorModel, xhat: np.ndarray, y: Lane, radius: Lane) -> Check:
    """Does the slab of the measured output meet the hull of the vertex estimates?

    :param model: the monitor's model.
    :param xhat: the vertex estimates ``(N, n_vertices, n)`` at this sample (13), or
        ``(n_vertices, n)`` for one env (then ``y`` and ``radius`` are floats).
    :param y: the measured outputs at this sample ``(N,)``, float64.
    :param radius: the bound on the estimates' error ``(N,)``: ``r_k = ε̄0 e^{−αkh} + d_k``
        (the radius :func:`shields.slab.slab_max` is given), plus the drift remainder ``R_k``
        when the coefficients may drift (:mod:`shields.drift`).
    """
    if y.__class__ is float:  # one env: numpy's per-call overhead would dominate
        s_min, s_max, w = _hull_outputs(model, xhat, radius)
        return Check("output slab", meets_hull(s_min, s_max, y, w), y, s_min, s_max, w)
    s = xhat @ model.c0  # (N, n_vertices)
    # a running minimum and maximum: a reduction along the short axis costs more
    if s.shape[1] == 1:  # a plant known exactly: its hull is one point
        s_min = s_max = s[:, 0]
    else:
        s_min, s_max = np.minimum(s[:, 0], s[:, 1]), np.maximum(s[:, 0], s[:, 1])
    for i in range(2, s.shape[1]):
        np.minimum(s_min, s[:, i], out=s_min)
        np.maximum(s_max, s[:, i], out=s_max)
    return _check("output slab", s_min, s_max, y, model.slab.half_width(radius))


def _hull_outputs(model: MonitorModel, xhat: np.ndarray, radius: float) -> tuple[float, ...]:
    """One env's ``(s_min, s_max, w)``: the hull's outputs and the slab's half-width."""
    slab = model.slab
    rows = xhat.tolist()
    if model.first_coordinate:  # c0 x = x_1 exactly, as the product gives it
        s = [row[0] for row in rows]
    else:
        s = [dot(slab.c0_list, row) for row in rows]
    return min(s), max(s), slab.half_width(radius)


def output_consistent(model: MonitorModel, xhat: np.ndarray, y: float, radius: float) -> bool:
    """:func:`output_check`'s verdict for one env, in Python floats.

    :param model: the monitor's model.
    :param xhat: the vertex estimates ``(n_vertices, n)``.
    :param y: the measured output.
    :param radius: ``r_k``, the bound on the estimate's error.
    """
    return bool(output_check(model, xhat, float(y), float(radius)).ok)


class ConsistencyMonitor:
    """The per-episode flags of one env (``num_envs=None``, Python scalars) or a batch of
    ``num_envs`` (arrays ``(N,)``), and the action on a flag: lane arithmetic
    (:mod:`shields.lanes`), one code path for both.

    Call :meth:`start` with a :func:`start_check` when envs start an episode and
    :meth:`record` with an :func:`output_check` after each step; :attr:`hold` is the mask of
    envs to keep in backup (``"backup"`` and ``"raise"``), :meth:`report` the keys
    :data:`MONITOR_KEYS` for ``info["shield"]``. Its lanes are replaced, never written in
    place, so a report hands them out without a copy.

    :param model: the monitor's model.
    :param num_envs: the batch size ``N``, or None for one env.
    :raises ShieldConfigError: when ``num_envs < 1``.
    """

    def __init__(self, model: MonitorModel, num_envs: int | None) -> None:
        if num_envs is not None and int(num_envs) < 1:
            raise ShieldConfigError(f"num_envs must be >= 1 or None, got {num_envs!r}")
        self.model = model
        like = 0.0 if num_envs is None else np.zeros(int(num_envs))
        #: This step's verdict per env (True until a check fails).
        self.consistent: Lane = negate(falses(like))
        #: Failed checks in the current episode, per env.
        self.inconsistencies: Lane = int_zeros(like)
        #: Envs held in backup until their episode ends.
        self.hold: Lane = falses(like)
        self._warned: Lane = falses(like)

    def start(self, check: Check, mask: np.ndarray | None = None) -> Lane:
        """New episodes in the envs of ``mask`` (all if None): clear their flags, then record
        their first-output check.

        :param check: a :func:`start_check` over the whole batch.
        :param mask: boolean ``(N,)``, the envs that start (a batch only).
        :return: :attr:`hold`.
        :raises InconsistentDataError: with ``"raise"``, when a first output fails.
        """
        self.inconsistencies = select(mask, 0, self.inconsistencies)
        self.hold = select(mask, False, self.hold)
        self._warned = select(mask, False, self._warned)
        return self.record(check, mask)

    def record(self, check: Check, mask: np.ndarray | None = None) -> Lane:
        """Count the envs of ``mask`` (all if None) where ``check`` failed, and act on them.

        :param check: a check over the whole batch (or the one env).
        :param mask: boolean ``(N,)``: the envs this check concerns (e.g. not the envs whose
            step was an autoreset); the others keep their verdict.
        :return: :attr:`hold`.
        :raises InconsistentDataError: with ``"raise"``, naming the check and the values.
        """
        ok = check.ok if mask is None else check.ok | ~np.asarray(mask, dtype=bool)
        self.consistent = select(mask, check.ok, self.consistent)
        if everywhere(ok):
            return self.hold
        bad = negate(ok)
        self.inconsistencies = self.inconsistencies + bad
        action = self.model.on_inconsistency
        if action == "warn":
            new = bad & negate(self._warned)
            if anywhere(new):
                self._warned = self._warned | new
                warnings.warn(describe(check, new), InconsistentDataWarning, stacklevel=3)
            return self.hold
        self.hold = self.hold | bad
        if action == "raise":
            raise InconsistentDataError(
                describe(check, bad) + "; the env's outputs contradict the model the shield "
                "certifies (plant polytope, action and output maps, start): check what the env "
                "declares, or pass on_inconsistency='backup' to hold the backup instead"
            )
        return self.hold

    def record_output(
        self,
        xhat: np.ndarray,
        y: Lane,
        radius: Lane,
        mask: np.ndarray | None = None,
        known: Lane | None = None,
    ) -> Lane:
        """:meth:`record` of :func:`output_check`; where the outputs are consistent (the common
        case) the same test without building the :class:`Check`.

        :param xhat: the vertex estimates (as :func:`output_check`).
        :param y: the measured outputs.
        :param radius: the bound on the estimates' error.
        :param mask: as :meth:`record`.
        :param known: the check's verdict when the caller has it already: the estimator's
            slab test is :func:`meets_hull` with this model's half-width
            (:attr:`shields.estimator.Estimator.last_consistent`). None: tested here.
        :return: :attr:`hold`.
        :raises InconsistentDataError: with ``"raise"``, naming the check and the values.
        """
        if known is None and y.__class__ is float:
            s_min, s_max, w = _hull_outputs(self.model, xhat, radius)
            known = meets_hull(s_min, s_max, y, w)
        if known is not None and everywhere(known if mask is None else known | ~mask):
            self.consistent = select(mask, known, self.consistent)
            return self.hold
        return self.record(output_check(self.model, xhat, y, radius), mask)

    def report(self) -> dict[str, Lane]:
        """``consistent`` (this step's verdict) and ``episode_inconsistencies`` (failed checks
        so far in the episode), as lanes (replaced, never written in place)."""
        return {"consistent": self.consistent, "episode_inconsistencies": self.inconsistencies}


def describe(check: Check, where: np.ndarray) -> str:
    """What failed, for a message: the check, the envs and their values (up to four).

    :param check: the check.
    :param where: boolean ``(N,)``, the envs to describe.
    """
    envs = np.flatnonzero(np.atleast_1d(where))
    y = np.atleast_1d(check.y)
    shown = "; ".join(
        f"env {i}: y = {float(y[i]):.9g}, the model allows "
        f"[{float(check.lo[i]):.9g}, {float(check.hi[i]):.9g}]"
        for i in envs[:4]
    )
    more = f" (and {len(envs) - 4} more)" if len(envs) > 4 else ""
    return f"the {check.name} check failed in {len(envs)} env(s): {shown}{more}"
