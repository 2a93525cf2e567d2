"""The conditions of the robustness table (:mod:`agents.comparison.robustness`): what the
trained arms meet instead of their training distribution, and whether the shield's guarantee
covers it. A light module (the definitions' heavy imports are inside :func:`conditions`), so that
``safe-exo robustness --help`` lists the names without numpy or torch."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, is_dataclass
from typing import Any

#: The standard deviation of the sensor noise on ``y``, as a fraction of the force limit.
Y_NOISE = 0.02
#: The conditions, in table order (:func:`conditions` defines them).
CONDITION_NAMES = (
    "nominal",
    "kh=3",
    "kh=14",
    "kh(t) rate-limited",
    "kh(t) switching",
    "y noise",
    "reference steps",
)


@dataclass(frozen=True)
class Condition:
    """One column of the robustness table: what the arms meet.

    :param name: its name in the table (one of :data:`CONDITION_NAMES`).
    :param description: what it is, in words.
    :param guarantee: whether the shield's guarantee covers it, and why not if it does not.
    :param guaranteed: True when it does.
    :param env_kwargs: the true env's keywords, over the runs' own.
    :param y_noise: the noise on the observed ``y / y_max`` (standard deviation).
    """

    name: str
    description: str
    guarantee: str
    guaranteed: bool
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    y_noise: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """The condition as JSON data (a schedule as its fields)."""
        kwargs = {k: asdict(v) if is_dataclass(v) else v for k, v in self.env_kwargs.items()}
        return {**asdict(self), "env_kwargs": json.loads(json.dumps(kwargs))}


def conditions(y_noise: float = Y_NOISE) -> dict[str, Condition]:
    """Every condition of the table, by name (see the module docstring).

    :param y_noise: the sensor noise of ``y noise``.
    :return: ``{name: condition}`` in the order of :data:`CONDITION_NAMES`.
    """
    from agents.verification.targets import PIECEWISE_KH, RATE_LIMITED_KH
    from safe_exo_env.exo import PAPER_KH_RANGE

    lo, hi = PAPER_KH_RANGE
    box = f"[{lo:g}, {hi:g}]"
    outside = f"no: the certificate covers kh in {box} only"
    varying = "no: the estimator assumes a constant kh"
    found = [
        Condition("nominal", f"the training distribution: kh ~ U{box}, multisine", "yes", True),
        Condition("kh=3", "stiffness 3", outside, False, {"kh_range": (3.0, hi), "kh": 3.0}),
        Condition("kh=14", "stiffness 14", outside, False, {"kh_range": (lo, 14.0), "kh": 14.0}),
        Condition(
            "kh(t) rate-limited",
            f"kh ramps in {box} at <= {RATE_LIMITED_KH.rate:g}/s",
            varying,
            False,
            {"kh_schedule": RATE_LIMITED_KH},
        ),
        Condition(
            "kh(t) switching",
            f"kh jumps between {lo:g} and {hi:g} every {PIECEWISE_KH.every} steps",
            varying,
            False,
            {"kh_schedule": PIECEWISE_KH},
        ),
        Condition(
            "y noise",
            f"Gaussian noise on the observed y, sd {y_noise:g}·y_max",
            "no: the estimator bounds the output error by rounding only",
            False,
            y_noise=y_noise,
        ),
        Condition(
            "reference steps",
            "smoothed random steps instead of the trained multisine",
            "yes: the certificate does not depend on the reference",
            True,
            {"reference": "steps"},
        ),
    ]
    return {c.name: c for c in found}
