"""What a controller may assume about an env: the contract between an env and a shield.

An env that wants to be shielded without arguments exposes ``shield_interface() ->
ControlInterface``. Any other env can be shielded by passing the same pieces explicitly.
Nothing here carries the true state or the true parameters: only the uncertain plant, the
period, the input bound and the maps between actions, forces and observations.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shields.errors import ShieldConfigError
from shields.plant import UncertainPlant


@dataclass(frozen=True)
class LinearActionMap:
    """``u = scale * action + offset`` (batched); the inverse maps a force back to an action."""

    scale: float
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.scale) or self.scale == 0.0 or not np.isfinite(self.offset):
            raise ShieldConfigError(
                f"action map needs a finite non-zero scale and finite offset, got "
                f"scale={self.scale!r}, offset={self.offset!r}"
            )

    def to_u(self, action: np.ndarray) -> np.ndarray:
        return np.asarray(action, dtype=float) * self.scale + self.offset

    def to_action(self, u: np.ndarray) -> np.ndarray:
        return (np.asarray(u, dtype=float) - self.offset) / self.scale


@dataclass(frozen=True)
class ObsOutputMap:
    """``y = scale * obs[..., index]``: where the measured output sits in an observation."""

    index: int
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.scale) or self.scale == 0.0:
            raise ShieldConfigError(f"output map needs a finite non-zero scale, got {self.scale!r}")

    def to_y(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=float)[..., self.index] * self.scale


@dataclass(frozen=True)
class ControlInterface:
    """Everything a shield needs from an env, and nothing that a real controller lacks.

    :param plant: the uncertain plant polytope (the parameter *range*, never the true value).
    :param dt: control period ``h`` in seconds; the action is held over it (ZOH).
    :param u_max: actuator limit ``ū``.
    :param action_map: action <-> force ``u``.
    :param output_map: observation -> measured output ``y``.
    :param certificate_path: a certificate file synthesized for this plant, if the env ships one.
    """

    plant: UncertainPlant
    dt: float
    u_max: float
    action_map: LinearActionMap
    output_map: ObsOutputMap
    certificate_path: Path | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.dt) or self.dt <= 0.0:
            raise ShieldConfigError(f"dt must be finite and > 0, got {self.dt!r}")
        if not np.isfinite(self.u_max) or self.u_max <= 0.0:
            raise ShieldConfigError(f"u_max must be finite and > 0, got {self.u_max!r}")
