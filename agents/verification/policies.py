"""The observation-only test policies of ``safe-exo verify``, batched over episodes.

Each sub-env of a batch runs one episode with its own policy kind and its own random stream,
so an episode's actions do not depend on the batch it runs in. The kinds:

* ``random``: ``a ~ U(-1, 1)`` every step;
* ``bang-bang``: ``a = ±1``, the level flips with probability ``dt/dwell`` per step,
  ``dwell ~ U(0.05, 1)`` s per episode;
* ``tracker``: a saturated PI tracker ``a = ff·ref + 2 e + 2 ∫e`` (``e = ref − y``) with
  conditional integration (anti-windup), unsafe because the reference asks for more than the
  limit;
* ``adversary``: ``a = sign(y)`` (push ``|y|`` outward; at ``y ≈ 0`` the sign of its trend).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.errors import AgentInputError

POLICIES = ("tracker", "random", "bang-bang", "adversary")
#: Steps of random draws taken from each stream at once: the same numbers as one draw per step
#: (a stream's doubles do not depend on how many are asked for per call), fewer calls.
CHUNK = 128


def _index(mask: np.ndarray) -> slice | np.ndarray:
    """The sub-envs in ``mask`` as a slice when contiguous (a view, no gather), else indices."""
    idx = np.flatnonzero(mask)
    if len(idx) and idx[-1] - idx[0] + 1 == len(idx):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


class BatchPolicy:
    """One episode's policy per sub-env, stepped as a batch.

    :param kinds: the policy of each sub-env, each one of :data:`POLICIES`.
    :param rngs: the random stream of each sub-env (one per episode).
    :param dt: control period (s).
    :param feedforward: the tracker's action per unit of reference.
    :param output_index: where the observation holds the output ``y``.
    :param reference_index: where it holds the reference.
    :raises AgentInputError: for an unknown policy, or not one kind and one generator
        per sub-env.
    """

    def __init__(
        self,
        kinds: Sequence[str],
        rngs: Sequence[np.random.Generator],
        dt: float,
        feedforward: float,
        *,
        output_index: int = 0,
        reference_index: int = 2,
    ) -> None:
        bad = sorted(set(kinds) - set(POLICIES))
        if bad:
            raise AgentInputError(f"policy must be one of {POLICIES}, got {bad[0]!r}")
        if len(kinds) != len(rngs) or not kinds:
            raise AgentInputError(
                f"kinds and rngs need one entry per sub-env, got {len(kinds)} and {len(rngs)}"
            )
        kind = np.asarray(kinds)
        self.num_envs = n = len(kinds)
        self.dt, self.ff = float(dt), float(feedforward)
        self._iy, self._iref = int(output_index), int(reference_index)
        self._groups = [(k, _index(kind == k)) for k in POLICIES if (kind == k).any()]
        # Per-episode draws made at the start, in the order of the single-env policy.
        self._dwell = np.array([rng.uniform(0.05, 1.0) for rng in rngs])
        self.level = np.array([rng.choice((-1.0, 1.0)) for rng in rngs])
        self.integral = np.zeros(n)
        self.y_prev = np.zeros(n)
        noisy = np.isin(kind, ("random", "bang-bang"))
        self._noisy = _index(noisy)
        self._noisy_rngs = [rng for rng, z in zip(rngs, noisy, strict=True) if z]
        self._noise = np.zeros(n)
        self._buffer = np.zeros((CHUNK, len(self._noisy_rngs)))  # a step's draws: one row
        self._t = 0

    def _draw(self) -> None:
        """This step's uniform draw of every random sub-env (refilled every :data:`CHUNK`)."""
        j = self._t % CHUNK
        if j == 0 and self._noisy_rngs:
            self._buffer = np.stack([rng.random(CHUNK) for rng in self._noisy_rngs], axis=1)
        if self._noisy_rngs:
            self._noise[self._noisy] = self._buffer[j]
        self._t += 1

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(num_envs, 1)`` (float32) for observations ``(num_envs, d)``.

        :param obs: the batch of observations.
        """
        y = np.asarray(obs[:, self._iy], dtype=float)
        a = np.empty(self.num_envs)
        self._draw()
        for kind, s in self._groups:
            if kind == "random":
                a[s] = -1.0 + 2.0 * self._noise[s]  # as Generator.uniform(-1, 1) computes it
            elif kind == "bang-bang":
                flip = self._noise[s] < self.dt / self._dwell[s]
                self.level[s] = np.where(flip, -self.level[s], self.level[s])
                a[s] = self.level[s]
            elif kind == "adversary":
                ys = y[s]
                trend = ys - self.y_prev[s]
                lead = np.where(np.abs(ys) > 1e-6, ys, np.where(trend != 0.0, trend, 1.0))
                a[s] = np.copysign(1.0, lead)
            else:  # PI with feedforward; integrate only while unsaturated (anti-windup)
                ref = np.asarray(obs[s, self._iref], dtype=float)
                e = ref - y[s]
                step = e * self.dt
                raw = self.ff * ref + 2.0 * e + 2.0 * (self.integral[s] + step)
                self.integral[s] += np.where(np.abs(raw) < 1.0, step, 0.0)
                a[s] = np.clip(raw, -1.0, 1.0)
        self.y_prev[:] = y
        return a.astype(np.float32).reshape(self.num_envs, 1)


class Policy:
    """One env's view of :class:`BatchPolicy` (a batch of one): ``policy(obs) -> (1,)``.

    :param kind: one of :data:`POLICIES`.
    :param rng: its random stream.
    :param dt: control period (s).
    :param feedforward: the tracker's action per unit of reference.
    """

    def __init__(self, kind: str, rng: np.random.Generator, dt: float, feedforward: float) -> None:
        self.batch = BatchPolicy([kind], [rng], dt, feedforward)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The action ``(1,)`` (float32) for one observation.

        :param obs: the observation.
        """
        return self.batch(np.asarray(obs)[None])[0]
