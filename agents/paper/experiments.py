"""The experiments of Section V.B as rollouts on ``SafeExo-v0``: policies, traces, figures.

There is no separate simulation: the true state ``x`` is read from ``info["privileged"]``
(evaluation only; the shield never reads it), ``B̂`` (35) from ``info["shield"]["B_hat"]`` and
the vertex estimates ``x̂_i`` (13) from the shield's core (:attr:`shields.ShieldCore.x_hat`).
:mod:`agents.paper.reproduce` runs them; :mod:`agents.paper.fig5` draws them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from safe_exo_env.exo import PAPER_KH
from shields.certificate import Certificate

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SineTracker:
    """Feedforward + P tracker of the observed reference: ``u = r + kp (r − y)``, clipped to ``ū``.

    The plant's static gain is 1 at every ``kh``, so ``u = r`` alone tracks slowly varying
    references; it follows ``1.2 sin(·)`` and therefore asks for ``|y| > 1`` (unsafe).

    :param kp: proportional gain on the force error.
    :param u_max: actuator scale ``ū`` (action ``= u/ū``).
    :param y_index: index of ``y/y_max`` in the observation.
    :param ref_index: index of ``ref/y_max`` in the observation.
    """

    kp: float = 2.0
    u_max: float = 1.2
    y_index: int = 0
    ref_index: int = 2

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The action for one observation.

        :param obs: the env's observation.
        :return: the action, ``(1,)`` in ``[-1, 1]``.
        """
        y, r = float(obs[self.y_index]), float(obs[self.ref_index])
        u = r + self.kp * (r - y)
        return np.array([np.clip(u / self.u_max, -1.0, 1.0)], dtype=np.float32)


def zero_policy(obs: np.ndarray) -> np.ndarray:
    """The zero nominal input of experiment (a).

    :param obs: the observation (unused).
    :return: the action ``[0]``.
    """
    return np.zeros(1, dtype=np.float32)


@dataclass(frozen=True, eq=False)
class Trace:
    """Signals of one run on the control grid, ``K`` steps, ``K + 1`` samples.

    :param t: sample times ``(K+1,)``.
    :param x: true state ``(K+1, n)`` (privileged, evaluation only).
    :param x_hat: vertex estimates ``(K+1, n_vertices, n)`` (NaN for an unshielded run).
    :param b_hat: ``B̂`` at each sample (NaN unshielded).
    :param ref: reference force at each sample.
    :param active: backup applied over step ``k`` ``(K,)``.
    :param cost: the env's ``info["cost"]`` per step ``(K,)``.
    """

    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    b_hat: np.ndarray
    ref: np.ndarray
    active: np.ndarray
    cost: np.ndarray


def run_experiment(
    cert: Certificate | None,
    *,
    x0: np.ndarray,
    seconds: float,
    policy: Policy,
    kh: float = PAPER_KH,
    shield_kwargs: dict[str, Any] | None = None,
) -> tuple[Trace, Any]:
    """Roll ``policy`` out on ``SafeExo-v0`` from ``x0``, behind a shield unless ``cert`` is None.

    :param cert: the shield's certificate (None: no shield).
    :param x0: the true initial state.
    :param seconds: the duration; the episode must last at least as long.
    :param policy: the nominal policy, observation -> action.
    :param kh: the true human stiffness.
    :param shield_kwargs: keyword arguments of ``BarrierShield``.
    :return: the trace and the shield (or the bare env when ``cert`` is None).
    :raises RuntimeError: if the episode ends before ``steps`` steps.
    """
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
    from shields.wrapper import BarrierShield

    env = gym.make("SafeExo-v0", reference="paper")
    runner: Any = env
    if cert is not None:
        runner = BarrierShield(env, certificate=cert, **(shield_kwargs or {}))
    steps = round(seconds / env.unwrapped.dt)
    obs, info = runner.reset(seed=0, options={"state": np.asarray(x0, float), "kh": kh})
    n = len(info["privileged"]["x"])
    shielded = cert is not None
    xs, refs = [info["privileged"]["x"]], [info["ref"]]
    xh = [runner.core.x_hat if shielded else np.full((1, n), np.nan)]
    bh = [info["shield"]["B_hat"] if shielded else np.nan]
    act, cost = np.zeros(steps, dtype=bool), np.zeros(steps)
    for k in range(steps):
        obs, _, terminated, truncated, info = runner.step(policy(obs))
        xs.append(info["privileged"]["x"])
        refs.append(info["ref"])
        cost[k] = info["cost"]
        if shielded:
            xh.append(runner.core.x_hat)
            bh.append(info["shield"]["B_hat"])
            act[k] = info["shield"]["active"]
        else:
            xh.append(xh[0])
            bh.append(np.nan)
        if (terminated or truncated) and k < steps - 1:
            raise RuntimeError(f"the episode ended after {k + 1} of {steps} steps")
    trace = Trace(
        t=env.unwrapped.dt * np.arange(steps + 1),
        x=np.array(xs),
        x_hat=np.array(xh),
        b_hat=np.array(bh),
        ref=np.array(refs),
        active=act,
        cost=cost,
    )
    return trace, runner


def trace_summary(trace: Trace, cert: Certificate) -> dict[str, Any]:
    """Per-experiment figures: the gap ``min_t (B̂ − B)`` (≥ 0 by (35)), peaks and backup time.

    :param trace: the experiment's trace.
    :param cert: the certificate whose norm defines ``B``.
    :return: the figures of ``reproduce.json``.
    """
    norm = cert.norm(trace.x)
    return {
        "seconds": float(trace.t[-1]),
        "steps": len(trace.active),
        "min_gap_b_hat_minus_b": float(np.min(trace.b_hat - (norm - 1.0))),
        "max_abs_y": float(np.abs(trace.x[:, 0]).max()),
        "max_norm_c": float(norm.max()),
        "initial_norm_c": float(norm[0]),
        "final_norm_c": float(norm[-1]),
        "backup_fraction": float(np.mean(trace.active)),
        "cost_total": float(trace.cost.sum()),
    }
