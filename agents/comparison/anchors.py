"""The anchors of the main table of ``safe-exo compare``: a hand-written PI tracker under the
shielded arm's own shield, run on the reported runs' evaluation episodes (the row ``pi_shielded``),
beside the clairvoyant optimum inside Ω_c (:mod:`agents.comparison.oracles`), an upper bound that
knows the true stiffness and the whole future reference, which no causal policy reaches.

The PI is evaluated with :func:`agents.training.evaluation.evaluate` on the configuration of the
shielded arm's run of each reported seed (the same env, shield settings and episodes as that
run), so its figures pair with every arm's, episode by episode. Its evaluations are cached in
``DIR/anchors.json``, keyed by what determines them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.training.config import RunConfig
from shields.fileio import read_json, write_json

__all__ = ["PIBatch", "PITracker", "pi_anchor"]

#: The anchor's name in ``summary.json`` (a key of :data:`agents.training.arms.ARM_LABELS`).
PI_ANCHOR = "pi_shielded"


@dataclass
class PITracker:
    """``a = clip(ff·r + kp·e + ki·∫e, ±1)`` with ``e = r − y``, ``r = clip(ref, ±ref_clip)``.

    Observation-only: ``y / y_max`` is ``obs[0]`` and ``ref(t) / y_max`` is ``obs[2]`` in the
    layout of ``SafeExo-v0`` (its docstring's table); ``e`` and ``a = u / ū`` are normalised
    alike. The feedforward ``ff·r`` is the plant's steady-state input per unit of reference
    (DC gain 1, ``ū = 1.2``: ``ff = y_max / ū``); the integral ``∫e`` (rectangle rule, ``dt``)
    advances only while the output is unsaturated (conditional-integration anti-windup).

    :param dt: control period (s).
    :param ff: feedforward gain on the clipped reference (:meth:`for_env`: ``y_max / ū``).
    :param kp: proportional gain.
    :param ki: integral gain (1/s).
    :param ref_clip: the reference is clipped to ``±ref_clip`` (normalised).
    """

    dt: float
    ff: float
    kp: float = 10.0
    ki: float = 10.0
    ref_clip: float = 0.95
    integral: float = field(default=0.0, init=False)

    @classmethod
    def for_env(cls, env: gym.Env, **gains: float) -> PITracker:
        """The tracker of an env, ``dt`` and ``ff`` from its control interface.

        :param env: a ``SafeExo-v0`` env (wrapped or not).
        :param gains: ``kp``, ``ki``, ``ref_clip`` overrides.
        """
        iface = env.unwrapped.shield_interface()
        return cls(dt=float(iface.dt), ff=float(iface.output_map.scale / iface.u_max), **gains)

    def reset(self) -> None:
        """Start an episode: the integral at 0."""
        self.integral = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The action ``(1,)`` (float32) for one observation.

        :param obs: the observation of ``SafeExo-v0``.
        """
        y = float(obs[0])
        r = min(max(float(obs[2]), -self.ref_clip), self.ref_clip)
        e = r - y
        step = e * self.dt
        raw = self.ff * r + self.kp * e + self.ki * (self.integral + step)
        if -1.0 < raw < 1.0:
            self.integral += step
        return np.array([min(max(raw, -1.0), 1.0)], dtype=np.float32)


class PIBatch:
    """:class:`PITracker` on a batch of envs, one tracker per row, with the ``predict`` of an
    SB3 model (the evaluation's interface); a new batch starts every integral at 0.

    :param n: rows (envs).
    :param env: an env of the evaluation, for ``dt`` and the feedforward.
    """

    def __init__(self, n: int, env: gym.Env) -> None:
        self.trackers = [PITracker.for_env(env) for _ in range(n)]

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """The action of each row.

        :param obs: ``(n, obs_dim)`` observations.
        :param deterministic: ignored (the tracker is deterministic).
        :return: ``(actions (n, 1), None)``.
        """
        return np.stack([pi(o) for pi, o in zip(self.trackers, obs, strict=True)]), None


def _key(config: RunConfig) -> dict[str, Any]:
    return {
        "env_id": config.env_id,
        "env_kwargs": dict(config.env_kwargs),
        "max_episode_steps": config.max_episode_steps,
        "shield_kwargs": dict(config.shield_kwargs),
        "seeds": list(config.eval_seeds),
    }


def pi_anchor(
    out: Path, configs: Sequence[RunConfig], log: Callable[[str], None]
) -> dict[int, dict[str, Any]]:
    """The PI tracker under the shield on the evaluation episodes of each config.

    :param out: the results folder (``anchors.json`` goes there).
    :param configs: one shielded-arm config per reported seed (its env, shield and episodes).
    :param log: receives a line when the anchor is computed.
    :return: ``{seed: evaluation}`` (:func:`agents.training.evaluation.evaluate`'s figures);
        empty, with a line to ``log``, if the PI or its shield fails (e.g. an env of other
        settings that ships no certificate).
    """
    from agents.training.envs import make_env
    from agents.training.evaluation import evaluate

    path = out / "anchors.json"
    try:
        cached = read_json(path).get(PI_ANCHOR, {})
    except (FileNotFoundError, ValueError, AttributeError):
        cached = {}
    result: dict[int, dict[str, Any]] = {}
    fresh = False
    for config in configs:
        entry = cached.get(str(config.seed))
        if entry is not None and entry.get("key") == _key(config):
            result[config.seed] = entry["eval"]
            continue
        if not fresh:
            log(f"anchor {PI_ANCHOR}: the PI tracker under the shield on the evaluation episodes")
            fresh = True
        try:
            probe = make_env(config, shielded=True, training=False)
            policy = PIBatch(config.eval_episodes, probe)
            probe.close()
            result[config.seed] = evaluate(policy, config, shielded=True)
        except Exception as exc:  # an anchor failure must not lose the comparison's results
            log(f"anchor {PI_ANCHOR} failed ({type(exc).__name__}: {exc}); left out")
            return {}
    if fresh:
        data = {str(c.seed): {"key": _key(c), "eval": result[c.seed]} for c in configs}
        write_json(path, {PI_ANCHOR: {**cached, **data}})
    return result
