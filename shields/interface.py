"""What a controller may assume about an env: the contract between an env and a shield.

An env that wants to be shielded without arguments exposes ``shield_interface() ->
ControlInterface``. Any other env can be shielded by passing the same pieces explicitly.
Nothing here carries the true state or the true parameters: only the uncertain plant, the
period, the input bound and the maps between actions, forces and observations.

A declaration is checked where it can be: :func:`resolve_interface` reads every (sub-)env's
declaration as it is and compares it with the interface the shield will use
(:mod:`shields.declared`), through wrappers it can trust (:mod:`shields.visibility`);
:class:`DeclarationWatch` compares it again at each reset; the start and the model are
checked against the measured outputs at run time (:mod:`shields.monitor`).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shields.certificate import Certificate
from shields.declared import Declaration, all_limits, conflict, interface_difference
from shields.errors import ShieldAssumptionWarning, ShieldConfigError
from shields.lane_constants import in_kinds
from shields.plant import UncertainPlant
from shields.visibility import TRANSPARENT_WRAPPERS as TRANSPARENT_WRAPPERS
from shields.visibility import (
    check_wrappers,
    opaque_reason,
    runs_elsewhere,
    sub_envs,
    wrapper_problem,
)


@dataclass(frozen=True)
class LinearActionMap:
    """``u = scale * action + offset`` (batched); the inverse maps a force back to an action."""

    scale: float
    offset: float = 0.0
    #: ``(scale, offset)`` in both lane kinds (:mod:`shields.lane_constants`).
    numbers: tuple[Any, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not np.isfinite(self.scale) or self.scale == 0.0 or not np.isfinite(self.offset):
            raise ShieldConfigError(
                f"action map needs a finite non-zero scale and finite offset, got "
                f"scale={self.scale!r}, offset={self.offset!r}"
            )
        object.__setattr__(self, "numbers", in_kinds((self.scale, self.offset)))

    # Plain arithmetic, so that floats and arrays alike go through the one rule.
    def to_u(self, action: Any) -> Any:
        """The force of an action.

        :param action: a float, or an array of them.
        """
        scale, offset = self.numbers[action.__class__ is np.ndarray]
        u = action * scale
        # an offset of 0 (the common case) changes nothing but the sign of a zero force
        return u if self.offset == 0.0 else u + offset

    def to_action(self, u: Any) -> Any:
        """The action of a force.

        :param u: a float, or an array of them.
        """
        scale, offset = self.numbers[u.__class__ is np.ndarray]
        return (u if self.offset == 0.0 else u - offset) / scale  # u - 0.0 is u


@dataclass(frozen=True)
class ObsOutputMap:
    """``y = scale * obs[..., index]``: where the measured output sits in an observation."""

    index: int
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.scale) or self.scale == 0.0:
            raise ShieldConfigError(f"output map needs a finite non-zero scale, got {self.scale!r}")

    def to_y(self, obs: np.ndarray) -> Any:
        """The measured output in an observation, in float64.

        :param obs: one observation ``(d,)`` (the output is a Python float) or a batch
            ``(N, d)`` (an array ``(N,)``).
        """
        obs = np.asarray(obs)
        if obs.ndim == 1:  # one env: a Python float, read without a 0-d array
            return float(obs[self.index]) * self.scale
        y = np.asarray(obs[..., self.index], dtype=float)  # only this column is converted
        return y if self.scale == 1.0 else y * self.scale  # x * 1.0 == x, bit for bit


@dataclass(frozen=True)
class ControlInterface:
    """Everything a shield needs from an env, and nothing that a real controller lacks.

    :param plant: the uncertain plant polytope (the parameter *range*, never the true value).
    :param dt: control period ``h`` in seconds; the action is held over it (ZOH).
    :param u_max: actuator limit ``ū``.
    :param action_map: action <-> force ``u``.
    :param output_map: observation -> measured output ``y``.
    :param certificate: the certificate synthesized for this plant, if the env ships one: one
        object, built once and handed out by every call of the env's ``shield_interface()``, so
        the SDP bounds memoised on it (:meth:`Certificate.remembered`) serve every shield.
    :param limits: the env's state constraints as rows ``f_i`` of ``|f_i x| ≤ 1`` (28), in the
        plant's observable canonical coordinates; a shield refuses a certificate whose
        ``Ω_c`` does not lie inside them. None: the env declares no limits.
    :param reset_state_key: the ``reset(options=...)`` key, if any, that sets the initial state
        ``x(0)`` in those coordinates; a shield reads it to refuse starts outside ``Ω_c``.
    :param starts_at_rest: every episode the env starts by itself begins at ``x(0) = 0``. With
        the estimator's filters started at zero its initial error is ``x(0)``, so a shield may
        then use ``ε̄0 = 0`` instead of "anywhere in ``Ω_c``" (``ε̄0 = 1``).
    :param segment_parameter: ``(name, lo, hi)`` when the plant's polytope is the segment
        from its first vertex (the parameter at ``lo``) to its last (at ``hi``), the
        coefficients affine in that one physical parameter (the exoskeleton's ``kh``): a
        shield maps a bound on the parameter's rate (``kh_rate_bound``) to the coefficients'.
    """

    plant: UncertainPlant
    dt: float
    u_max: float
    action_map: LinearActionMap
    output_map: ObsOutputMap
    certificate: Certificate | None = None
    limits: np.ndarray | None = None
    reset_state_key: str | None = None
    starts_at_rest: bool = False
    segment_parameter: tuple[str, float, float] | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.dt) or self.dt <= 0.0:
            raise ShieldConfigError(f"dt must be finite and > 0, got {self.dt!r}")
        if not np.isfinite(self.u_max) or self.u_max <= 0.0:
            raise ShieldConfigError(f"u_max must be finite and > 0, got {self.u_max!r}")
        if self.limits is not None:
            rows = np.array(self.limits, dtype=float).reshape(-1, self.plant.order)
            if not np.all(np.isfinite(rows)):
                raise ShieldConfigError(f"limits must be finite rows, got {self.limits!r}")
            rows.setflags(write=False)
            object.__setattr__(self, "limits", rows)
        seg = self.segment_parameter
        if seg is not None:
            name, lo, hi = seg
            if not (isinstance(name, str) and np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ShieldConfigError(
                    f"segment_parameter must be (name, lo, hi) with finite lo < hi, got {seg!r}"
                )


def _own(base: Any, label: str) -> Declaration:
    provider = getattr(base, "shield_interface", None)
    found = provider() if callable(provider) else None
    dt = getattr(base, "dt", None)
    return Declaration(label, found if isinstance(found, ControlInterface) else None, dt)


def read_declarations(env: Any) -> list[Declaration]:
    """Every declaration the shield can read from ``env``: its own, each ``SyncVectorEnv``
    sub-env's (``shield_interface()`` and ``dt``, as they are), or an ``AsyncVectorEnv``'s
    ``shield_interface()`` through ``call``.

    :param env: a Gymnasium env or vector env.
    """
    base = env.unwrapped
    if callable(getattr(base, "shield_interface", None)) or not hasattr(base, "num_envs"):
        return [_own(base, "the env")]
    subs = sub_envs(base)
    if subs is not None:
        return [_own(sub.unwrapped, f"sub-env {i}") for i, sub in enumerate(subs)]
    if not runs_elsewhere(base):
        return [_own(base, "the env")]
    try:
        # only the declaration: a remote sub-env without an attribute asked for loses its pipe
        found = list(base.call("shield_interface"))
    except AttributeError:
        return [Declaration("the env", None, getattr(base, "dt", None))]
    return [
        Declaration(f"sub-env {i}", f if isinstance(f, ControlInterface) else None, None)
        for i, f in enumerate(found)
    ]


def _blind_spots(env: Any, check_layers: bool) -> tuple[list[str], list[str]]:
    """What the shield cannot check: the wrappers it then trusts the given maps through, and
    why it cannot see into the env at all (both empty: it can check everything).

    With ``check_layers`` a wrapper that may change what passes is refused (the shield relies
    on the declared maps); without, it is reported (the user restated the maps).
    """
    layers_found: list[str] = []
    opaque_found: list[str] = []

    def layers(top: Any, label: str) -> None:
        if check_layers:
            check_wrappers(top)
        layer = top
        while hasattr(layer, "env") and layer is not layer.unwrapped:
            why = wrapper_problem(layer)
            if why is not None:
                layers_found.append(f"{label}: {why}")
            layer = layer.env
        opaque = opaque_reason(top.unwrapped)
        if opaque is not None:
            opaque_found.append(f"{label}: {opaque}")

    layers(env, "the env")
    base = env.unwrapped
    if callable(getattr(base, "shield_interface", None)):
        return layers_found, opaque_found
    for i, sub in enumerate(sub_envs(base) or []):
        layers(sub, f"sub-env {i}")
    if runs_elsewhere(base):
        opaque_found.append(
            f"{type(base).__name__} runs its sub-envs in other processes, where the shield "
            "cannot check the wrappers between them and their declared interface (use a "
            "native vector env, vectorization_mode='vector_entry_point', or a SyncVectorEnv)"
        )
    return layers_found, opaque_found


def resolve_interface(
    env: Any,
    *,
    interface: ControlInterface | None = None,
    plant: UncertainPlant | None = None,
    dt: float | None = None,
    u_max: float | None = None,
    action_map: LinearActionMap | None = None,
    output_map: ObsOutputMap | None = None,
) -> ControlInterface:
    """The env's :class:`ControlInterface`, with every explicitly passed piece taking over,
    checked against every declaration the shield can read.

    ``dt`` and every limit are read from each (sub-)env as it is (:func:`read_declarations`)
    and compared with the interface the shield will use: a period or a start other than the
    env's, a plant polytope that does not contain the env's, an actuator limit above the
    env's, or a reset option other than the env's is refused; the limits of every sub-env
    are kept (the certificate must cover them all). An env the shield cannot see into
    (see :mod:`shields.visibility`) needs ``interface=`` and gets a
    :class:`ShieldAssumptionWarning` saying what the shield then trusts.

    :param env: a Gymnasium env or vector env.
    :param interface: a whole interface replacing the env's.
    :param plant: the uncertain plant.
    :param dt: the control period (s).
    :param u_max: the actuator limit.
    :param action_map: action ↔ force map.
    :param output_map: observation → output map.
    :raises ShieldConfigError: when a piece is neither passed nor declared, a declaration
        contradicts the interface, or the env cannot be seen into and no ``interface=`` is given.
    """
    maps_given = interface is not None or (action_map is not None and output_map is not None)
    wrapped, opaque = _blind_spots(env, check_layers=not maps_given)
    blind = wrapped + opaque
    decls = read_declarations(env)
    if opaque and interface is None:
        raise ShieldConfigError(
            f"the shield cannot see into the env: {'; '.join(opaque)}. Pass interface= "
            "explicitly, describing the actions, observations and start that reach the shield"
        )
    declared = [d.interface for d in decls if d.interface is not None]
    base = interface if interface is not None else (declared[0] if declared else None)
    if interface is None and not maps_given and len(declared) < len(decls):
        base = None  # a sub-env that declares nothing: its maps are unknown
    if base is not None and interface is None and not maps_given:
        for d in decls[1:]:
            for name in ("action_map", "output_map"):
                if d.interface is not None and getattr(d.interface, name) != getattr(base, name):
                    raise ShieldConfigError(
                        f"{d.label} declares another {name} than {decls[0].label}; shield "
                        "each sub-env alone or pass interface= explicitly"
                    )
    pieces = {
        "plant": plant if plant is not None else getattr(base, "plant", None),
        "dt": dt if dt is not None else getattr(base, "dt", None),
        "u_max": u_max if u_max is not None else getattr(base, "u_max", None),
        "action_map": action_map if action_map is not None else getattr(base, "action_map", None),
        "output_map": output_map if output_map is not None else getattr(base, "output_map", None),
    }
    missing = [name for name, value in pieces.items() if value is None]
    if missing:
        raise ShieldConfigError(
            f"the env {env.unwrapped.__class__.__name__} (or a sub-env) has no "
            f"shield_interface(), so pass {', '.join(missing)} explicitly"
        )
    candidate = ControlInterface(
        **pieces,
        certificate=getattr(base, "certificate", None),
        limits=getattr(base, "limits", None),
        reset_state_key=getattr(base, "reset_state_key", None),
        starts_at_rest=bool(getattr(base, "starts_at_rest", False)),
        # a plant given in place of the env's has no declared parameter
        segment_parameter=getattr(base, "segment_parameter", None) if plant is None else None,
    )
    for d in decls:
        why = conflict(candidate, d)
        if why is not None:
            raise ShieldConfigError(why)
    if blind:
        warnings.warn(
            f"the shield cannot see into the env ({'; '.join(blind)}). It trusts that the "
            f"interface it was given describes what reaches it: actions map to forces as "
            f"{candidate.action_map}, the output is {candidate.output_map}, the period is "
            f"{candidate.dt} s, the actuator limit {candidate.u_max}, and the episodes start "
            + ("at rest" if candidate.starts_at_rest else "anywhere inside Ω_c")
            + (
                f" or where reset option {candidate.reset_state_key!r} says"
                if candidate.reset_state_key
                else ""
            )
            + ". Only the declarations it can read were compared with it.",
            ShieldAssumptionWarning,
            stacklevel=4,
        )
    limits = all_limits(candidate, decls)
    if limits is None:
        return candidate
    return ControlInterface(**{**vars(candidate), "limits": limits})


def _bases(env: Any) -> list[Any]:
    """The envs whose declarations :func:`read_declarations` reads (not remote sub-envs)."""
    base = env.unwrapped
    subs = None if callable(getattr(base, "shield_interface", None)) else sub_envs(base)
    return [base] if subs is None else [sub.unwrapped for sub in subs]


def _config_refs(base: Any) -> dict[str, Any]:
    """The attributes a declaration is read from: ``dt`` and every frozen dataclass (a
    configuration such as SafeExo's ``cfg``), by reference."""
    return {
        name: value
        for name, value in vars(base).items()
        if name == "dt"
        or (
            dataclasses.is_dataclass(value)
            and not isinstance(value, type)
            and value.__dataclass_params__.frozen  # type: ignore[union-attr]
        )
    }


class DeclarationWatch:
    """The declarations an env gave when its shield was built, compared again at each reset.

    A shield checks at construction that its interface agrees with what the env declares;
    an env reconfigured afterwards (its ``unwrapped.cfg`` replaced, say) would step with
    another period, plant or limits than the shield certifies. :meth:`check` is cheap: it
    compares by reference the attributes a declaration is read from (``dt`` and every frozen
    dataclass attribute of each visible (sub-)env), and only when one was rebound reads the
    declarations again and refuses any change. A declaration computed from other mutable
    state, or an ``AsyncVectorEnv``'s sub-envs, is not re-read.

    :param env: the env handed to the shield.
    """

    def __init__(self, env: Any) -> None:
        self.env = env
        self.remote = runs_elsewhere(env.unwrapped)
        self.declarations = [] if self.remote else read_declarations(env)
        self._bases = [] if self.remote else _bases(env)
        self._refs = [_config_refs(b) for b in self._bases]

    def _rebound(self) -> bool:
        return any(
            getattr(base, name, None) is not value
            for base, refs in zip(self._bases, self._refs, strict=True)
            for name, value in refs.items()
        )

    def check(self) -> None:
        """Refuse an env whose declarations changed since the shield was built.

        :raises ShieldConfigError: naming the (sub-)env and the field that changed.
        """
        if self.remote or not self._rebound():
            return
        for old, new in zip(self.declarations, read_declarations(self.env), strict=True):
            changed = None
            if old.dt != new.dt:
                changed = "dt"
            elif (old.interface is None) != (new.interface is None):
                changed = "shield_interface()"
            elif old.interface is not None and new.interface is not None:
                changed = interface_difference(old.interface, new.interface)
            if changed is not None:
                raise ShieldConfigError(
                    f"{new.label}'s declared {changed} changed since the shield was built "
                    "(its configuration was replaced): the shield certifies the env as it was; "
                    "build a new shield around the reconfigured env"
                )
        self._refs = [_config_refs(b) for b in self._bases]
