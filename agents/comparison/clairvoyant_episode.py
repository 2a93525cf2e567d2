"""One ``SafeExo-v0`` episode as the clairvoyant oracle sees it: read, modelled, replayed.

The oracle's side of the env (:mod:`agents.comparison.clairvoyant` holds the programme): the
episode's
privileged data (true ``kh``, start, whole future reference) read through the public step
interface, the exact zero-order-hold maps of its plant at the true ``kh`` with the env's
sub-sample constraint rows, and the replay of an open-loop action sequence through the real
env. The env's constants are read from the env itself, never retyped here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import scipy.linalg

from agents.errors import AgentInputError, ClairvoyantError

ENV_ID = "SafeExo-v0"
#: An episode longer than this is refused (the programme grows with it).
MAX_STEPS = 100_000


@dataclass(frozen=True)
class EpisodeData:
    """What the oracle reads of one seeded episode (privileged: evaluation only).

    :param seed: the env seed. :param kh: the true stiffness.
    :param x0: the true start, canonical coordinates ``(y, ẏ + (be/me) y)``.
    :param ref: ``ref(t_k) / y_max`` at ``t_1 .. t_N`` (the samples the rewards compare with).
    :param me: exoskeleton mass. :param be: damping. :param dt: control period (s).
    :param u_max: actuator limit ``ū`` (``u = ū a``). :param y_max: force limit.
    :param ydot_max: force-rate limit.
    :param substeps: ``M``: the env checks the constraints at ``τ_m = m dt / M``, m = 0..M.
    :param action_penalty: ``λ`` of the reward. :param error_clip: ``c²``, the error's clip.
    """

    seed: int
    kh: float
    x0: np.ndarray
    ref: np.ndarray
    me: float
    be: float
    dt: float
    u_max: float
    y_max: float
    ydot_max: float
    substeps: int
    action_penalty: float
    error_clip: float

    @property
    def horizon(self) -> int:
        """``N``, the number of steps of the episode."""
        return int(self.ref.shape[0])


def make_env(env_kwargs: dict[str, Any]) -> gym.Env:
    """``gymnasium.make("SafeExo-v0", **env_kwargs)``, the env an episode is read from.

    :param env_kwargs: keyword arguments of ``gymnasium.make``.
    :raises AgentInputError: if ``env_kwargs`` is not a dict.
    """
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    if not isinstance(env_kwargs, dict):
        raise AgentInputError(f"env_kwargs must be a dict, got {env_kwargs!r}")
    return gym.make(ENV_ID, **env_kwargs)


def _env_constants(env: gym.Env) -> dict[str, Any]:
    """The env's own parameters (not retyped here): dynamics, limits, checks and reward."""
    from safe_exo_env.task import ERROR_CLIP

    cfg = env.unwrapped.cfg
    return {
        "me": float(cfg.me),
        "be": float(cfg.be),
        "dt": float(env.unwrapped.dt),
        "u_max": float(cfg.u_max),
        "y_max": float(cfg.y_max),
        "ydot_max": float(cfg.ydot_max),
        "substeps": int(cfg.substeps),
        "action_penalty": float(cfg.action_penalty),
        "error_clip": float(ERROR_CLIP),
    }


def read_episode(env: gym.Env, seed: int) -> EpisodeData:
    """Reset ``env`` with ``seed`` and read the episode's kh, start and whole reference.

    The reference does not depend on the actions, so it is read from ``info["ref"]`` along one
    rollout of the action 0 (the env's public step interface, no private table); the rollout's
    length is the episode's horizon (its time limit).

    :param env: a ``SafeExo-v0`` env (from ``gymnasium.make``; it is reset).
    :param seed: the env seed.
    :return: the episode's data.
    :raises AgentInputError: for a seed that is not an int >= 0, or an episode that
        does not end by its time limit (or has none within :data:`MAX_STEPS` steps).
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise AgentInputError(f"seeds must be ints >= 0, got {seed!r}")
    _, info = env.reset(seed=int(seed))
    priv = info["privileged"]
    const = _env_constants(env)
    zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    refs: list[float] = []
    while True:
        _, _, terminated, truncated, step_info = env.step(zero)
        refs.append(float(step_info["ref"]))
        if truncated:
            break
        if terminated:
            raise AgentInputError(
                f"the episode of seed {seed} terminated after {len(refs)} steps of action 0; "
                "the oracle needs an episode that ends by its time limit"
            )
        if len(refs) >= MAX_STEPS:
            raise AgentInputError(
                f"the episode of seed {seed} has no time limit within {MAX_STEPS} steps; "
                "give env_kwargs a max_episode_steps"
            )
    return EpisodeData(
        seed=int(seed),
        kh=float(priv["kh"]),
        x0=np.array(priv["x"], dtype=float),
        ref=np.array(refs) / const["y_max"],
        **const,
    )


def zoh_maps(ep: EpisodeData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact ZOH maps of the episode's plant at its true ``kh``.

    ``ẋ = A x + b u``, ``A = [[-be/me, 1], [-kh/me, 0]]``, ``b = [0, kh/me]`` (4)-(5), and
    ``[x(τ); u] = expm([[A, b], [0, 0]] τ) [x; u]`` for ``u`` held over the step.

    :param ep: the episode.
    :return: ``Ad (2, 2)``, ``bd (2,)`` (per unit force) and the constraint rows
        ``G (2 M, 3)`` acting on ``[x_k; u_k]``: rows ``0..M-1`` give ``y(τ_m) / y_max``,
        rows ``M..2M-1`` give ``ẏ(τ_m) / ẏ_max``, at ``τ_m = m dt / M``, m = 1..M (m = 0 is the
        previous step's ``m = M``; the start is checked on its own).
    """
    c = ep.be / ep.me
    aug = np.zeros((3, 3))
    aug[:2, :2] = [[-c, 1.0], [-ep.kh / ep.me, 0.0]]
    aug[1, 2] = ep.kh / ep.me
    m = ep.substeps
    E = np.stack([scipy.linalg.expm(aug * (ep.dt * j / m)) for j in range(1, m + 1)])[:, :2]
    rows_y = E[:, 0, :] / ep.y_max
    rows_d = (E[:, 1, :] - c * E[:, 0, :]) / ep.ydot_max
    return E[-1, :, :2], E[-1, :, 2], np.concatenate([rows_y, rows_d])


def replay(env: gym.Env, seed: int, actions: np.ndarray) -> tuple[float, float]:
    """``(return, total cost)`` of an open-loop action sequence on the seeded episode.

    :param env: the env (it is reset with ``seed``).
    :param seed: the env seed.
    :param actions: the actions ``a_k``, shape ``(N,)``; the episode must end with the last.
    :raises ClairvoyantError: if the replayed episode ends early.
    """
    env.reset(seed=int(seed))
    total, cost = 0.0, 0.0
    dtype = env.action_space.dtype
    for k, ak in enumerate(actions):
        _, r, terminated, truncated, info = env.step(np.array([ak], dtype=dtype))
        total += float(r)
        cost += float(info["cost"])
        if (terminated or truncated) and k != len(actions) - 1:
            raise ClairvoyantError(f"the replay of seed {seed} ended early, at step {k + 1}")
    return total, cost
