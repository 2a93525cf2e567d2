"""From an env and the shield's keywords to a configured core, the part both wrappers share.

The data path runs one way: the env's declared interface (:mod:`shields.interface`) and the
explicit keywords → the certificate, checked against the env's plant and limits → the
estimator and the sampled-data margin → :class:`shields.logic.ShieldCore`. The wrappers of
:mod:`shields.wrapper` only adapt that core to Gymnasium's single and vector envs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from shields.actions import action_bounds
from shields.certificate import Certificate
from shields.drift_options import check_rate_options, drift_model
from shields.errors import CertificateMismatchError, InvalidStateError, ShieldConfigError
from shields.estimator import EstimatorModel
from shields.field_kinds import check_field_kinds
from shields.interface import (
    ControlInterface,
    DeclarationWatch,
    LinearActionMap,
    ObsOutputMap,
    resolve_interface,
)
from shields.learner import append_features, check_features, observed_space, shaped_reward
from shields.logic import ShieldCore
from shields.margin import sampled_data_margin
from shields.monitor import check_on_inconsistency
from shields.plant import UncertainPlant


def resolve_certificate(
    certificate: Certificate | str | Path | None, iface: ControlInterface
) -> Certificate:
    """Load/validate the certificate and refuse one that does not certify the env's plant.

    :param certificate: a certificate, a path to one, or None for the one the env ships (its
        interface's object itself, so that the SDP bounds memoised on it are shared by every
        shield built on that env's certificate).
    :param iface: the env's control interface.
    :raises ShieldConfigError: when none is given and the env ships none.
    :raises CertificateMismatchError: when it does not cover the env's plant or input bound.
    """
    if certificate is None:
        if iface.certificate is None:
            raise ShieldConfigError(
                "no certificate given and the env ships none: synthesize one "
                "(`safe-exo synthesize --plant FILE.toml --out cert.json`) and pass it"
            )
        certificate = iface.certificate
    if not isinstance(certificate, Certificate):
        certificate = Certificate.load(certificate)
    certificate.require_matches(iface.plant, u_max=iface.u_max)
    if iface.limits is not None:
        reach = certificate.composite.dual(iface.limits)  # max |f x| over Ω_c, per row
        for f, r in zip(iface.limits, np.atleast_1d(reach), strict=True):
            if r > 1.0 + 1e-9:
                raise CertificateMismatchError(
                    f"the certificate does not cover the env's limit |f x| <= 1 with f = "
                    f"{f.tolist()}: its certified set reaches |f x| = {r:.4g}. Synthesize a "
                    "certificate for the env's limits (put the row in [constraints] F)"
                )
    return certificate


def _eps(space: gym.Space) -> float:
    dtype = np.dtype(getattr(space, "dtype", None) or np.float64)
    return float(np.finfo(dtype if dtype.kind == "f" else np.float64).eps)


def rounding_error(
    cert: Certificate, observation_space: gym.Space, action_space: gym.Space, eps0_bound: float
) -> float:
    """``ε_y`` for an output read from a float observation and a backup sent as a float action.

    Two roundings of ``|y| ≤ y_bound`` (``y_bound`` is the largest ``|y|`` on
    ``max(1, ε̄0)·Ω_c``, the support function of ``c0``), plus the rounding of the backup
    action, ``|Δu| ≤ eps·ū``, which acts like an output error of ``eps·ū/|k|`` in ``u = k y``.

    :param cert: the certificate enforced.
    :param observation_space: the env's (single) observation space.
    :param action_space: the env's (single) action space.
    :param eps0_bound: ``ε̄0``, the bound on ``‖x(0)‖_c``.
    """
    y_bound = max(1.0, eps0_bound) * float(cert.composite.dual(cert.plant.c0))
    return 2.0 * _eps(observation_space) * y_bound + _eps(action_space) * cert.u_max / abs(cert.k)


#: The settings that describe the env's interface (see :func:`resolve_interface`).
INTERFACE_KEYS = ("interface", "plant", "dt", "u_max", "action_map", "output_map")


@dataclass(frozen=True)
class ShieldSettings:
    """The options of :class:`BarrierShield` and :class:`VectorBarrierShield`: their one home,
    defaults and documentation. The wrappers take them as ``settings=`` and/or as keywords
    (:meth:`with_overrides`). Each option is held to the type annotated here when the settings
    are made (:func:`shields.field_kinds.check_field_kinds`: a string where a number belongs
    is a :class:`ShieldConfigError` naming the option); ranges are checked where they are used.

    :param b_upper: ``B̄``: switch to backup at ``B̂ ≥ B̄`` (tightened by the margin).
    :param b_lower: ``B_``: hand back at ``B̂ ≤ B_`` (tightened alike).
    :param eps0_bound: ``ε̄0``, a bound on ``‖x(0)‖_c`` for the episodes the env starts by
        itself; None takes it from the env's interface: 0 when it declares that it starts at
        rest, else 1 ("anywhere in Ω_c"). A reset that sets the state through the reset option
        the interface declares uses ``max(ε̄0, ‖x0‖_c)`` for that episode, and a state outside
        ``Ω_c`` is refused.
    :param intervention_penalty: reward subtracted per overridden step.
    :param correction_penalty: reward subtracted per unit of ``|a_applied − a_proposed|``
        (action units; see :func:`shields.learner.shaped_reward`).
    :param observe_shield: shield quantities appended to the observation, names from
        :data:`shields.learner.SHIELD_FEATURES` (``B_hat``, ``mode``, ``filters``).
    :param always_backup: apply the backup every step (the paper's experiment (a)).
    :param output_error: ``ε_y``, a bound on the error of the measured output; None takes
        the rounding of the observation's float type (see :func:`rounding_error`).
    :param backup_band_rate: ``r < 0``: in backup mode a valid proposal passes clipped into
        ``[k·y_k − δ̄, k·y_k + δ̄]``, ``δ̄`` the largest band that keeps the boundary rate
        ``σ ≤ r`` (:mod:`shields.margin`; about 1 s of SDPs at construction); None: the paper's
        backup ``u = k·y_k``.
    :param output_slab: narrow the hull of the vertex estimates by the measured output, a
        sound tightening of (35) (:mod:`shields.estimator`); None: on for plants with at most
        3 vertices (as the exoskeleton's 2), where it costs no more than twice (35); False:
        the paper's (35).
    :param on_inconsistency: what the consistency monitor (:mod:`shields.monitor`) does when
        the measured outputs contradict the model (the first output the declared start, or
        a later one the hull of the vertex estimates): ``"backup"`` (hold that env in backup
        for the rest of its episode), ``"raise"`` (:class:`InconsistentDataError`) or
        ``"warn"`` (:class:`InconsistentDataWarning`, once per episode and env).
    :param kh_rate_bound: ``ρ``, a bound on the rate of the env's segment parameter (the
        exoskeleton's stiffness: ``|k̇h| ≤ ρ`` per second) within an episode; the switch then
        uses ``B̂ + R_k``, sound for any such drift (:mod:`shields.drift`). None: constant.
    :param coefficient_rate_bound: the same for any plant, on its coefficients: one bound on
        ``‖ṗ‖_∞`` or one per coefficient (``ρ_a1..ρ_an, ρ_b1..ρ_bn``); ``a1`` and ``b1`` must
        stay fixed (refused otherwise). Not with ``kh_rate_bound``.
    :param interface: a :class:`ControlInterface` replacing the env's
        (``env.unwrapped.shield_interface()``); the pieces below override single parts.
    :param plant: the uncertain plant.
    :param dt: control period (s).
    :param u_max: actuator limit.
    :param action_map: action <-> force map.
    :param output_map: observation -> output map.
    """

    b_upper: float = -0.01
    b_lower: float = -0.02
    eps0_bound: float | None = None
    intervention_penalty: float = 0.0
    correction_penalty: float = 0.0
    observe_shield: tuple[str, ...] = ()
    always_backup: bool = False
    output_error: float | None = None
    backup_band_rate: float | None = None
    output_slab: bool | None = None
    on_inconsistency: str = "backup"
    kh_rate_bound: float | None = None
    coefficient_rate_bound: Any = None
    interface: ControlInterface | None = None
    plant: UncertainPlant | None = None
    dt: float | None = None
    u_max: float | None = None
    action_map: LinearActionMap | None = None
    output_map: ObsOutputMap | None = None

    def __post_init__(self) -> None:
        check_field_kinds(self, ShieldConfigError)
        for name in ("intervention_penalty", "correction_penalty"):
            penalty = getattr(self, name)
            if not np.isfinite(penalty) or penalty < 0.0:  # a real number: check_field_kinds
                raise ShieldConfigError(f"{name} must be a finite number >= 0, got {penalty!r}")
        check_on_inconsistency(self.on_inconsistency)
        check_rate_options(self.kh_rate_bound, self.coefficient_rate_bound)
        # frozen: normalise the sequence in place once, at construction
        object.__setattr__(self, "observe_shield", check_features(self.observe_shield))

    @classmethod
    def option_names(cls) -> tuple[str, ...]:
        """The options' names: the keywords the wrappers take besides ``certificate`` and
        ``settings``."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def with_overrides(
        cls, settings: ShieldSettings | None = None, **overrides: Any
    ) -> ShieldSettings:
        """``settings`` (default: the defaults) with the keywords ``overrides`` replacing fields.

        :param settings: the base settings.
        :param overrides: field names and their values.
        :raises ShieldConfigError: for a keyword that names no field (listing the valid ones),
            or a ``settings`` that is not a :class:`ShieldSettings`.
        """
        if settings is not None and not isinstance(settings, ShieldSettings):
            raise ShieldConfigError(
                f"settings must be a ShieldSettings or None, got {type(settings).__name__}"
            )
        names = list(cls.option_names())
        unknown = sorted(set(overrides) - set(names))
        if unknown:
            raise ShieldConfigError(
                f"unknown shield option(s) {unknown}; the options are {names} (and certificate)"
            )
        base = settings if settings is not None else cls()
        return dataclasses.replace(base, **overrides) if overrides else base


def build_core(
    env: Any,
    certificate: Certificate | str | Path | None,
    settings: ShieldSettings,
    action_space: gym.Space,
    observation_space: gym.Space,
    num_envs: int | None,
) -> tuple[ControlInterface, Certificate, ShieldSettings, ShieldCore]:
    """The one recipe: interface → certificate → estimator model → margin → core, each input
    entering once.

    :param env: the env (or vector env) to shield.
    :param certificate: a certificate, a path to one, or None for the env's.
    :param settings: the shield's options.
    :param action_space: the env's (single) action space.
    :param observation_space: the env's (single) observation space.
    :param num_envs: batch size, or None for one env in Python floats.
    :return: the interface, the certificate, the settings with ``eps0_bound`` resolved, and
        the core.
    """
    interface = resolve_interface(env, **{k: getattr(settings, k) for k in INTERFACE_KEYS})
    if settings.eps0_bound is None:
        settings = dataclasses.replace(
            settings, eps0_bound=0.0 if interface.starts_at_rest else 1.0
        )
    certificate = resolve_certificate(certificate, interface)
    output_error = settings.output_error
    if output_error is None:
        output_error = rounding_error(
            certificate, observation_space, action_space, settings.eps0_bound
        )
    model = EstimatorModel.build(
        certificate,
        interface.dt,
        eps0_bound=settings.eps0_bound,
        output_error=output_error,
        output_slab=settings.output_slab,
    )
    margin = sampled_data_margin(
        model,
        b_upper=settings.b_upper,
        b_lower=settings.b_lower,
        band_rate=settings.backup_band_rate,
    )
    drift = drift_model(
        model, interface, certificate, settings.kh_rate_bound, settings.coefficient_rate_bound
    )
    core = ShieldCore(
        model,
        margin,
        u_max=interface.u_max,
        num_envs=num_envs,
        always_backup=settings.always_backup,
        action_map=interface.action_map,
        action_bounds=action_bounds(action_space),
        action_dtype=action_space.dtype,
        on_inconsistency=settings.on_inconsistency,
        drift=drift,
    )
    return interface, certificate, settings, core


class ShieldBase:
    """What both wrappers share: configuration from the env, and the attributes it sets."""

    # The wrappers construct it through _configure; the attributes are the public face.

    interface: ControlInterface
    certificate: Certificate
    core: ShieldCore
    settings: ShieldSettings

    def _configure(
        self,
        env: Any,
        action_space: gym.Space,
        observation_space: gym.Space,
        num_envs: int | None,
        certificate: Certificate | str | Path | None,
        settings: ShieldSettings,
    ) -> None:
        """Build the core (:func:`build_core`) and the adapters' pieces.

        :param certificate: the wrapper's ``certificate``.
        :param settings: its options.
        """
        self.interface, self.certificate, self.settings, self.core = build_core(
            env, certificate, settings, action_space, observation_space, num_envs
        )
        # issue 20 (7): the env's declarations, compared again at every reset (_start_bound)
        self._declarations = DeclarationWatch(env)
        self._omap = self.interface.output_map
        low, high = self.core.action_bounds
        self._action_width = high - low
        self._observe = self.settings.observe_shield
        n_filters = self.core.theta.shape[-1]
        self._observed_space = observed_space(observation_space, self._observe, n_filters)

    def _observation(self, obs: Any) -> Any:
        """The observation the learner sees: the env's, with the shield's features if asked."""
        if not self._observe:
            return obs
        core = self.core
        return append_features(obs, self._observe, core.b_hat, core.backup, core.theta)

    def _shaped(self, reward: Any, decision: Any, counted: np.ndarray | None = None) -> Any:
        """The learner's reward (:func:`shields.learner.shaped_reward`); envs not ``counted``
        (a vector env's autoreset step) pay no penalty."""
        s = self.settings
        if not (s.intervention_penalty or s.correction_penalty):
            return reward
        shaped = shaped_reward(
            reward, decision, s.intervention_penalty, s.correction_penalty, self._action_width
        )
        return shaped if counted is None else np.where(counted, shaped, reward)

    @property
    def margin(self) -> float:
        """The sampled-data rise margin ``m`` of one period (see :mod:`shields.margin`)."""
        return self.core.margin.rise

    def _start_bound(
        self, options: dict[str, Any] | None
    ) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """The episode's ``ε̄0`` and start state when the reset sets the initial state, else
        ``(None, None)`` (the default); refuses, before the env resets, a start the shield
        cannot certify.

        With the filters started at zero the estimator's initial error is ``x(0)`` itself, so
        ``B̂ ≥ B`` (35) needs ``ε̄0 ≥ ‖x(0)‖_c``: a start the user sets (through the reset option
        the env's interface declares) is known, so its norm is used, and only a start inside
        ``Ω_c`` is certified. The state is the user's own input, not something the shield
        measures.
        """
        self._declarations.check()  # issue 20 (7): refuse an env reconfigured since
        key = self.interface.reset_state_key
        # Options that are no mapping are the env's to refuse, with its own error.
        if key is None or not isinstance(options, Mapping) or options.get(key) is None:
            return None, None
        try:
            x0 = np.asarray(options[key], dtype=float)
        except (TypeError, ValueError):
            x0 = np.full(self.certificate.n, np.nan)
        if x0.shape[-1:] != (self.certificate.n,) or not np.isfinite(x0).all():
            raise InvalidStateError(
                f"reset option {key!r} = {options[key]!r} is not a finite start state of "
                f"{self.certificate.n} numbers (one row per env)"
            )
        norms = np.atleast_1d(self.certificate.norm(x0))
        worst = float(norms.max())
        if worst > 1.0:
            raise InvalidStateError(
                f"reset option {key!r} = {np.asarray(options[key]).tolist()} starts outside the "
                f"certified set: ‖x0‖_c = {worst:.6g} > 1, which no shield can certify; start "
                "inside Ω_c (‖x0‖_c ≤ 1)"
            )
        return np.maximum(norms, self.settings.eps0_bound), x0
