"""From the shield's rate options to the drift remainder's tables (:mod:`shields.drift`).

Two ways to state how fast the plant may change within an episode:

- ``kh_rate_bound = ρ`` (1/s, in the units of the env's declared segment parameter, the
  exoskeleton's stiffness ``kh``): the env declares its plant as the segment from the first
  vertex (the parameter at ``lo``) to the last (at ``hi``),
  :attr:`shields.interface.ControlInterface.segment_parameter`; ``|k̇h| ≤ ρ`` then bounds each
  coefficient's rate by ``ρ |d_m| / (hi − lo)``, ``d`` the segment's vector of coefficients.
- ``coefficient_rate_bound`` for any plant: one number bounding ``‖ṗ‖_∞`` over the
  coefficients ``p = (a, b)``, or ``2n`` of them, one per coefficient (``ρ_a1 .. ρ_an,
  ρ_b1 .. ρ_bn``).

Both end in :func:`shields.drift.drift_channels`, which refuses what it cannot bound (a drift of
``a1`` or ``b1``), saying how to fix it. ``0`` is a valid rate (nothing moves: ``R = 0``).
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from shields.certificate import Certificate
from shields.drift import DriftModel
from shields.errors import ShieldConfigError
from shields.estimator import EstimatorModel
from shields.interface import ControlInterface


def check_rate_options(kh_rate_bound: Any, coefficient_rate_bound: Any) -> None:
    """Refuse a rate that is not a finite number ``>= 0`` (or ``2n`` of them), or both options.

    :param kh_rate_bound: the option as given.
    :param coefficient_rate_bound: the option as given.
    :raises ShieldConfigError: naming the option and its value.
    """
    if kh_rate_bound is not None and coefficient_rate_bound is not None:
        raise ShieldConfigError(
            f"give kh_rate_bound ({kh_rate_bound!r}) or coefficient_rate_bound "
            f"({coefficient_rate_bound!r}), not both: the first is mapped to the second"
        )
    if kh_rate_bound is not None and not _rate(kh_rate_bound):
        raise ShieldConfigError(
            f"kh_rate_bound must be a finite number >= 0 (1/s), or None, got {kh_rate_bound!r}"
        )
    if coefficient_rate_bound is not None:
        rates = np.asarray(coefficient_rate_bound, dtype=object).ravel()
        if rates.size == 0 or not all(_rate(r) for r in rates):
            raise ShieldConfigError(
                "coefficient_rate_bound must be a finite number >= 0 or one per coefficient "
                f"(ρ_a1..ρ_an, ρ_b1..ρ_bn, 1/s), or None, got {coefficient_rate_bound!r}"
            )


def _rate(value: Any) -> bool:
    return (
        isinstance(value, numbers.Real)
        and not isinstance(value, bool)
        and bool(np.isfinite(value))
        and value >= 0.0
    )


def coefficient_rates(
    interface: ControlInterface, kh_rate_bound: float | None, coefficient_rate_bound: Any
) -> float | np.ndarray | None:
    """The bound on the coefficients' rate the options state (None: constant coefficients).

    :param interface: the env's interface (its plant and declared segment parameter).
    :param kh_rate_bound: ``ρ`` on the segment parameter, or None.
    :param coefficient_rate_bound: the coefficients' bound, or None.
    :raises ShieldConfigError: for ``kh_rate_bound`` on an env that declares no segment
        parameter.
    """
    check_rate_options(kh_rate_bound, coefficient_rate_bound)
    if coefficient_rate_bound is not None:
        rates = np.asarray(coefficient_rate_bound, dtype=float)
        return float(rates) if rates.ndim == 0 else rates
    if kh_rate_bound is None:
        return None
    seg = interface.segment_parameter
    if seg is None:
        raise ShieldConfigError(
            f"kh_rate_bound={kh_rate_bound!r} needs an env that declares the one parameter its "
            "plant's segment moves with (ControlInterface.segment_parameter, as SafeExo-v0 "
            "declares kh), and this env or the plant given declares none: state the bound on "
            "the coefficients instead, coefficient_rate_bound=ρ (or one rate per coefficient)"
        )
    _, lo, hi = seg
    plant = interface.plant
    V = np.hstack([plant.a, plant.b])
    return float(kh_rate_bound) * np.abs(V[-1] - V[0]) / (hi - lo)


def drift_model(
    model: EstimatorModel,
    interface: ControlInterface,
    certificate: Certificate,
    kh_rate_bound: float | None,
    coefficient_rate_bound: Any,
) -> DriftModel | None:
    """The remainder's tables for the estimator's period, error radius and output error.

    :param model: the estimator's model (period ``h``, ``max(1, ε̄0)``, ``ε_y``).
    :param interface: the env's interface.
    :param certificate: the certificate enforced (its polytope caps each coefficient's change).
    :param kh_rate_bound: see :func:`coefficient_rates`.
    :param coefficient_rate_bound: see :func:`coefficient_rates`.
    :return: None when neither option is given.
    :raises ShieldConfigError: for a bad rate, or a drift :mod:`shields.drift` cannot bound.
    """
    rates = coefficient_rates(interface, kh_rate_bound, coefficient_rate_bound)
    if rates is None:
        return None
    return DriftModel.build(
        certificate,
        model.h,
        rates,
        radius=model.eps0_max,
        output_error=model.output_error,
    )
