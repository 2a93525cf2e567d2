"""A plain Gymnasium env of the third-order plant in ``third_order.toml``: "shield your own env".

It knows nothing about shields. To shield it, pass what a controller may assume explicitly::

    from agents.examples.third_order import CERTIFICATE_FILE, PLANT_FILE, ThirdOrderEnv
    from shields import BarrierShield, LinearActionMap, ObsOutputMap, load_problem

    env = ThirdOrderEnv()
    shielded = BarrierShield(
        env, certificate=CERTIFICATE_FILE, plant=load_problem(PLANT_FILE).plant, dt=env.dt,
        u_max=1.0, action_map=LinearActionMap(1.0), output_map=ObsOutputMap(index=0),
    )

The plant file and its certificate ship as package data beside this module (found with
:mod:`importlib.resources`, so this works from any folder). The certificate comes from
``safe-exo synthesize --plant third_order.toml --out third_order_certificate.json``.
"""

from __future__ import annotations

import math
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from scipy.linalg import expm

_DATA = resources.files(__package__ or "agents.examples")
#: The plant file (TOML): the coefficient box, the backup gain and the constraints.
PLANT_FILE = Path(os.fspath(_DATA / "third_order.toml"))
#: The certificate synthesized from :data:`PLANT_FILE`.
CERTIFICATE_FILE = Path(os.fspath(_DATA / "third_order_certificate.json"))


def _vector(name: str, value: Any) -> np.ndarray:
    """A reset option: 3 finite numbers (a scalar is broadcast)."""
    try:
        v = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    except (TypeError, ValueError):
        v = np.full(3, np.nan)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"options[{name!r}] must be 3 finite numbers, got {value!r}")
    return v


class ThirdOrderEnv(gym.Env):
    """Track a reference with ``P(s) = b3 / (s³ + a1 s² + a2 s + a3)``, coefficients in a box.

    The true coefficients are drawn uniformly inside the box of the TOML file per episode (or
    set with ``reset(options={"a": a, "b": b, "state": x0})``); the state is the observable
    canonical one (4)-(5), so ``y = x1``. The action ``a ∈ [-1, 1]`` is the force ``u = u_max a``,
    held over ``dt`` and discretised exactly (ZOH, matrix exponential). A finite action outside
    the box is saturated and counts an ``actuator`` violation. Observation
    ``[y, u applied, ref]``; reward ``-(y - ref)²``. Constraints, checked on the true state at the
    sample and at ``substeps`` sub-samples inside each step: ``|f x| <= 1`` (the TOML's ``F``),
    ``|y| <= u_max/|k|`` (the output bound (31) of Ω_c) and ``|u| <= u_max``.
    ``info["cost"]`` counts the violated constraints; ``info["privileged"] = {"x", "a", "b"}``
    is for evaluation only.

    :param dt: control period (s).
    :param substeps: constraint sub-samples per step.
    :param reference: ``"multisine"`` (random, peak 0.5-1.25 of the output limit) or ``"sine"``
        (``1.2 y_max sin(0.05·2π t)``, the paper's reference scaled to this plant).
    :param max_episode_steps: truncation horizon.
    :param plant_file: the TOML plant file whose coefficient box the true plant is drawn from.
    :raises ValueError: for a ``dt``, reference or count out of range.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        dt: float = 0.02,
        substeps: int = 10,
        reference: str = "multisine",
        max_episode_steps: int = 500,
        plant_file: str | Path = PLANT_FILE,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        for name, n in (("substeps", substeps), ("max_episode_steps", max_episode_steps)):
            if not (isinstance(n, int) and n >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {n!r}")
        if reference not in ("multisine", "sine"):
            raise ValueError(f"reference must be 'multisine' or 'sine', got {reference!r}")
        spec = tomllib.loads(Path(plant_file).read_text())
        self.a_box = np.array(spec["plant"]["a"], dtype=float)
        self.b_box = np.array(spec["plant"]["b"], dtype=float)
        self.F = np.array(spec["constraints"]["F"], dtype=float).reshape(-1, 3)
        self.u_max = float(spec["constraints"]["u_max"])
        self.y_max = self.u_max / abs(float(spec["backup"]["k"]))
        self.dt, self.substeps, self.reference = float(dt), int(substeps), reference
        self.max_episode_steps = int(max_episode_steps)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        high = np.array([np.inf, self.u_max, 1.25 * self.y_max], dtype=np.float32)
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)

    def _ref(self, t: float) -> float:
        return sum(A * math.sin(2.0 * math.pi * f * t + p) for A, f, p in self._sines)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: a plant drawn from the box, a new reference, the start at rest.

        :param seed: the generator's seed (Gymnasium's).
        :param options: ``a``, ``b`` (the true plant) and ``state`` (the start), each replacing
            the draw.
        :return: the first observation and ``info``.
        :raises ValueError: for another option.
        """
        super().reset(seed=seed)
        opts, rng = dict(options or {}), self.np_random
        if not set(opts) <= {"a", "b", "state"}:
            raise ValueError(f"options keys must be among 'a', 'b', 'state', got {options!r}")
        # Drawn even when overridden, so that the reference does not depend on the options.
        a = rng.uniform(self.a_box[:, 0], self.a_box[:, 1])
        b = rng.uniform(self.b_box[:, 0], self.b_box[:, 1])
        a, b, x0 = (_vector(k, opts.get(k, v)) for k, v in (("a", a), ("b", b), ("state", 0.0)))
        if self.reference == "sine":
            self._sines = [(1.2 * self.y_max, 0.05, 0.0)]
        else:
            freqs, phases = rng.uniform(0.05, 0.3, 2), rng.uniform(0, 2 * np.pi, 2)
            peak = rng.uniform(0.5, 1.25) * self.y_max  # sometimes beyond the output limit
            self._sines = [(peak / 2.0, f, p) for f, p in zip(freqs, phases, strict=True)]
        A = np.zeros((4, 4))  # augmented [[A, b], [0, 0]] of the canonical form (4)-(5)
        A[:3, 0], A[0, 1], A[1, 2], A[:3, 3] = -a, 1.0, 1.0, b
        taus = self.dt * np.arange(1, self.substeps + 1) / self.substeps
        E = np.stack([expm(A * t)[:3] for t in taus])  # (M, 3, 4): x(τ_m) from [x; u]
        self._E, self._a, self._b = E, a, b
        # Constraint rows at every sub-sample, scaled so that a violation is a value > 1.
        rows = np.vstack([self.F, [1.0 / self.y_max, 0.0, 0.0]])
        self._C = np.einsum("rn,mnk->mrk", rows, E).reshape(-1, 4)
        self._x, self._k = x0, 0
        y, ref = float(x0[0]), self._ref(0.0)
        obs = np.array([y, 0.0, ref], dtype=np.float32)
        return obs, self._info(0.0, False, False, False, y, ref)

    def _info(
        self, cost: float, state: bool, output: bool, actuator: bool, y: float, ref: float
    ) -> dict[str, Any]:
        return {
            "cost": cost,
            "violations": {"state": state, "output": output, "actuator": actuator},
            "y": y,
            "ref": ref,
            "privileged": {"x": self._x.copy(), "a": self._a.copy(), "b": self._b.copy()},
        }

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``u = u_max · clip(action, -1, 1)`` over one period.

        :param action: the normalised actuator command.
        :return: Gymnasium's ``(obs, reward, terminated, truncated, info)``.
        :raises ValueError: for an action that is not finite.
        """
        act = float(np.asarray(action, dtype=float).reshape(-1)[0])
        if not math.isfinite(act):
            raise ValueError(f"action must be finite, got {action!r}")
        actuator = abs(act) > 1.0
        u = self.u_max * max(-1.0, min(1.0, act))
        z = np.append(self._x, u)
        peaks = np.abs(self._C @ z).reshape(self.substeps, -1).max(axis=0)
        state, output = bool(np.any(peaks[:-1] > 1.0)), bool(peaks[-1] > 1.0)
        self._x = self._E[-1] @ z
        self._k += 1
        y, ref = float(self._x[0]), self._ref(self._k * self.dt)
        cost = float(state + output + actuator)
        obs = np.array([y, u, ref], dtype=np.float32)
        truncated = self._k >= self.max_episode_steps
        return (
            obs,
            -((y - ref) ** 2),
            False,
            truncated,
            self._info(cost, state, output, actuator, y, ref),
        )
