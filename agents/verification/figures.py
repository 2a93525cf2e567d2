"""Per-step figures of ``safe-exo verify``'s episodes, read from a vector env's ``info``."""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.errors import AgentInputError
from shields import Certificate


def constraint_rows(cert: Certificate) -> np.ndarray:
    """Rows ``r`` with ``|r·x| ≤ 1`` for the state constraints (28) and the output bound (31).

    :param cert: the certificate.
    """
    return np.vstack([cert.spec.F, cert.plant.c0 * abs(cert.k) / cert.u_max])


def true_state(info: dict[str, Any]) -> np.ndarray | None:
    """The true states ``(num_envs, n)`` from a vector env's ``info["privileged"]["x"]``, or
    ``None`` when the env does not report them (then ``B̂ ≥ B`` and ``‖x‖_c`` are not
    checked; violations are still counted through ``info["cost"]``).

    :param info: the vector env's info.
    """
    try:
        x = info["privileged"]["x"]
    except (KeyError, TypeError):
        return None
    return np.asarray(x, dtype=float)


def step_costs(info: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(info["cost"] > 0, actuator flag)`` per sub-env; the flag is False when not reported.

    :param info: the vector env's info after a step.
    :raises AgentInputError: when the env does not report ``info["cost"]``.
    """
    if "cost" not in info:
        raise AgentInputError(
            "verify counts violations through info['cost'] (> 0 on a step that breaks a "
            f"constraint), but the env's info has keys {sorted(info)}"
        )
    violations = info.get("violations")
    actuator = violations.get("actuator", False) if isinstance(violations, dict) else False
    return np.asarray(info["cost"], dtype=float) > 0.0, np.asarray(actuator, dtype=bool)


def first_at(first: np.ndarray, now: np.ndarray, k: int) -> None:
    """Record step ``k`` in ``first`` where ``now`` holds and nothing was recorded yet.

    :param first: per episode, the first step recorded (−1: none yet), updated in place.
    :param now: per episode, whether the event happens at step ``k``.
    :param k: the step.
    """
    first[(first < 0) & now] = k
