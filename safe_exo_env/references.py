"""Reference contact-force generators of ``SafeExo-v0``.

A *generator* (frozen parameters, one per env) draws a *signal* (frozen per-episode parameters)
from the episode's random generator at reset; the signal is a deterministic function of time,
evaluated once per episode on the control grid so that steps only index a table. Every signal is
clipped to ``±generator.bound`` so that the observation space has finite, honest bounds.

Named generators (``SafeExoEnv(reference=NAME)``):

* ``"paper"``: ``1.2 sin(0.05·2π t)``, the reference of the paper's experiment (b); it asks for
  ``|y| = 1.2 > 1`` and is therefore unsafe to track.
* ``"multisine"`` (default): a sum of slow sines (0.02-0.12 Hz, random phases) scaled so that its
  peak over the first 20 s is drawn uniformly in [0.7, 1.3]; about half the episodes ask for a
  force above the limit.
* ``"steps"``: random piecewise-constant levels (dwell 2-6 s, peak in [0.7, 1.3]) joined by
  smooth 1 s ramps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from safe_exo_env.errors import EnvConfigError

_TWO_PI = 2.0 * math.pi
#: Grid intervals over the window on which a multi-sine's peak is normalised.
_NORM_POINTS = 400


def _smoothstep(s: np.ndarray) -> np.ndarray:
    """``3s² - 2s³`` on [0, 1], 0 below, 1 above: C¹ transitions with slope at most 1.5."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _check_range(name: str, value: tuple[float, float], *, positive: bool = True) -> None:
    try:
        lo, hi = value
        ok = math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0.0 or not positive)
    except (TypeError, ValueError):  # not a pair of real numbers
        ok = False
    if not ok:
        raise EnvConfigError(
            f"{name} must be a finite range (lo, hi) with {'0 < ' if positive else ''}lo <= hi, "
            f"got {value!r}"
        )


def _check_number(name: str, value: float, *, zero: bool = False) -> None:
    """Refuse a ``value`` that is not a finite number ``> 0`` (``>= 0`` with ``zero``)."""
    try:
        ok = math.isfinite(value) and (value >= 0.0 if zero else value > 0.0)
    except TypeError:  # not a real number at all, e.g. a string from a config file
        ok = False
    if not ok:
        raise EnvConfigError(f"{name} must be finite and {'>=' if zero else '>'} 0, got {value!r}")


@dataclass(frozen=True, eq=False)
class SineSignal:
    """``clip(fade(t) Σ_k A_k sin(2π f_k t + φ_k), ±bound)``, ``fade``: 0→1 over ``fade_in`` s."""

    amplitudes: np.ndarray
    frequencies: np.ndarray
    phases: np.ndarray
    fade_in: float
    bound: float

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """The reference at times ``t``.

        :param t: times (s), any shape.
        :return: the reference, the shape of ``t``.
        """
        t = np.asarray(t, dtype=float)
        return _sines(
            self.amplitudes[None],
            self.frequencies[None],
            self.phases[None],
            t.reshape(-1),
            self.fade_in,
            self.bound,
        )[0].reshape(t.shape)


def _sines(
    A: np.ndarray, F: np.ndarray, P: np.ndarray, t: np.ndarray, fade_in: float, bound: float
) -> np.ndarray:
    """Batched :class:`SineSignal` evaluation: ``A, F, P (n, K)``, ``t (T,)`` -> ``(n, T)``."""
    arg = _TWO_PI * t[None, :, None] * F[:, None, :] + P[:, None, :]
    r = np.einsum("ntk,nk->nt", np.sin(arg), A)
    if fade_in > 0.0:
        r *= _smoothstep(t / fade_in)
    return np.clip(r, -bound, bound, out=r)


def _sines_grid(
    A: np.ndarray,
    F: np.ndarray,
    P: np.ndarray,
    k0: int,
    count: int,
    h: float,
    fade_in: float,
    bound: float,
    block: int = 32,
) -> np.ndarray:
    """:func:`_sines` on the regular grid ``t_j = (k0 + j) h``, ``j < count``, ``(n, count)``.

    Angle addition, ``sin(α_q + β_r) = sin α_q cos β_r + cos α_q sin β_r`` with ``j = q B + r``,
    needs ``2(Q + B)`` sines per component instead of ``count`` and turns the sum over the
    components into one batched matrix product: a reset stays cheap for hundreds of envs.
    """
    n = A.shape[0]
    q = -(-count // block)
    base = (k0 + block * np.arange(q)) * h
    fine = np.arange(block) * h
    w = _TWO_PI * F[:, :, None]
    alpha = w * base + P[:, :, None]  # (n, K, Q)
    beta = w * fine  # (n, K, B)
    AA = np.concatenate([A, A], axis=1)[:, :, None]
    left = (AA * np.concatenate([np.sin(alpha), np.cos(alpha)], axis=1)).transpose(0, 2, 1)
    right = np.concatenate([np.cos(beta), np.sin(beta)], axis=1)
    r = np.matmul(np.ascontiguousarray(left), right).reshape(n, q * block)[:, :count]
    if fade_in > 0.0:  # only the first fade_in seconds change
        t = (k0 + np.arange(count)) * h
        ramp = t < fade_in
        r[:, ramp] *= _smoothstep(t[ramp] / fade_in)
    return np.clip(r, -bound, bound, out=r)


@dataclass(frozen=True, eq=False)
class StepSignal:
    """``levels[0]`` until ``times[0]``, then smooth ramps of width ``ramp`` to each next level."""

    times: np.ndarray
    levels: np.ndarray
    ramp: float
    bound: float

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """The reference at times ``t``.

        :param t: times (s), any shape.
        :return: the reference, the shape of ``t``.
        """
        t = np.asarray(t, dtype=float)
        jumps = np.diff(self.levels)
        r = self.levels[0] + _smoothstep((t[..., None] - self.times) / self.ramp) @ jumps
        return np.clip(r, -self.bound, self.bound)


@runtime_checkable
class ReferenceGenerator(Protocol):
    """What the env needs from a generator: a bound on ``|ref|`` and a per-episode draw."""

    @property
    def bound(self) -> float:
        """The bound on ``|ref|``: every signal of :meth:`sample` stays within it."""
        ...

    def sample(self, rng: np.random.Generator) -> SineSignal | StepSignal:
        """One episode's signal.

        :param rng: the env's random generator.
        """
        ...


@dataclass(frozen=True)
class PaperReference:
    """``amplitude · sin(frequency · 2π t)``: deterministic, draws nothing from ``rng``."""

    amplitude: float = 1.2
    frequency: float = 0.05

    def __post_init__(self) -> None:
        _check_number("amplitude", self.amplitude)
        _check_number("frequency", self.frequency)

    @property
    def bound(self) -> float:
        """The bound on ``|ref|``."""
        return float(self.amplitude)

    def sample(self, rng: np.random.Generator) -> SineSignal:
        """The paper's sine (no draw).

        :param rng: unused (the signal is deterministic).
        """
        return SineSignal(
            amplitudes=np.array([self.amplitude]),
            frequencies=np.array([self.frequency]),
            phases=np.zeros(1),
            fade_in=0.0,
            bound=self.bound,
        )


@dataclass(frozen=True)
class MultiSineReference:
    """Slow random multi-sines whose peak over ``[0, window]`` is uniform in ``peak_range``.

    :param n_components: number of sines; weights uniform in [0.5, 1] before scaling.
    :param frequency_range: sine frequencies in Hz, drawn uniformly.
    :param peak_range: the episode's peak ``max |ref|`` over the window, drawn uniformly.
    :param fade_in: seconds over which the signal fades in from 0 (the plant starts at rest).
    :param window: seconds over which the peak is measured (the default episode length).
    """

    n_components: int = 3
    frequency_range: tuple[float, float] = (0.02, 0.12)
    peak_range: tuple[float, float] = (0.7, 1.3)
    fade_in: float = 2.0
    window: float = 20.0

    def __post_init__(self) -> None:
        if not (isinstance(self.n_components, int) and self.n_components >= 1):
            raise EnvConfigError(f"n_components must be an int >= 1, got {self.n_components!r}")
        _check_range("frequency_range", self.frequency_range)
        _check_range("peak_range", self.peak_range)
        _check_number("fade_in", self.fade_in, zero=True)
        _check_number("window", self.window)

    @property
    def bound(self) -> float:
        """The bound on ``|ref|``."""
        return float(self.peak_range[1])

    def sample(self, rng: np.random.Generator) -> SineSignal:
        """One episode's multi-sine (:meth:`sample_many` of one generator).

        :param rng: the env's random generator.
        """
        return self.sample_many([rng])[0]

    def sample_many(self, rngs: Sequence[np.random.Generator]) -> list[SineSignal]:
        """One draw per generator (as :meth:`sample` would), normalised as one batch.

        :param rngs: the generators, one per env.
        """
        k = self.n_components
        # One call per generator: frequencies, phases, weights (k each), then the peak.
        U = np.stack([rng.random(3 * k + 1) for rng in rngs])
        (f_lo, f_hi), (p_lo, p_hi) = self.frequency_range, self.peak_range
        F = f_lo + (f_hi - f_lo) * U[:, :k]
        P = _TWO_PI * U[:, k : 2 * k]
        W = 0.5 + 0.5 * U[:, 2 * k : 3 * k]
        # Peak over the window on a 0.05 s grid (at 20 s): resolved to 2e-4 relative at 0.12 Hz.
        unit = _sines_grid(
            W, F, P, 0, _NORM_POINTS + 1, self.window / _NORM_POINTS, self.fade_in, math.inf
        )
        peak = p_lo + (p_hi - p_lo) * U[:, 3 * k]
        A = W * (peak / np.maximum(np.abs(unit).max(axis=1), 1e-12))[:, None]
        return [SineSignal(A[i], F[i], P[i], self.fade_in, self.bound) for i in range(len(U))]


@dataclass(frozen=True)
class StepsReference:
    """Random levels held for ``dwell_range`` seconds, joined by smooth ramps of ``ramp`` s.

    The first level is 0 (the plant starts at rest); the largest level reached within
    ``window`` is set to ``±peak`` with ``peak`` uniform in ``peak_range``. After the last
    drawn switch the last level holds.
    """

    dwell_range: tuple[float, float] = (2.0, 6.0)
    peak_range: tuple[float, float] = (0.7, 1.3)
    ramp: float = 1.0
    window: float = 20.0

    def __post_init__(self) -> None:
        _check_range("dwell_range", self.dwell_range)
        _check_range("peak_range", self.peak_range)
        _check_number("ramp", self.ramp)
        _check_number("window", self.window)

    @property
    def bound(self) -> float:
        """The bound on ``|ref|``."""
        return float(self.peak_range[1])

    def sample(self, rng: np.random.Generator) -> StepSignal:
        """One episode's smoothed steps.

        :param rng: the env's random generator.
        """
        n = math.ceil(self.window / self.dwell_range[0]) + 1
        times = np.cumsum(rng.uniform(*self.dwell_range, size=n))
        levels = np.concatenate([[0.0], rng.uniform(-1.0, 1.0, size=n)])
        peak = rng.uniform(*self.peak_range)
        # Levels whose ramp completes within the window; the largest becomes the peak.
        inside = max(1, int(np.searchsorted(times, self.window - self.ramp, side="right")))
        j = 1 + int(np.argmax(np.abs(levels[1 : inside + 1])))
        levels *= peak
        levels[j] = math.copysign(peak, levels[j])
        return StepSignal(times, levels, self.ramp, self.bound)


def evaluate_grid(signals: Sequence[object], k0: int, count: int, h: float) -> np.ndarray:
    """Values at ``t_j = (k0 + j) h``, ``(len(signals), count)``; multi-sines of one shape
    are evaluated as one batch.

    :param signals: one signal per env.
    :param k0: the first sample index.
    :param count: the number of samples.
    :param h: the sample period (s).
    """
    first = signals[0]
    if isinstance(first, SineSignal) and all(
        type(s) is SineSignal
        and s.amplitudes.shape == first.amplitudes.shape
        and s.fade_in == first.fade_in
        and s.bound == first.bound
        for s in signals
    ):
        stack = lambda name: np.stack([getattr(s, name) for s in signals])  # noqa: E731
        return _sines_grid(
            stack("amplitudes"),
            stack("frequencies"),
            stack("phases"),
            k0,
            count,
            h,
            first.fade_in,
            first.bound,
        )
    t = (k0 + np.arange(count)) * h
    return np.stack([np.asarray(s(t), dtype=float) for s in signals])  # type: ignore[operator]


def sample_many(generator: ReferenceGenerator, rngs: Sequence[np.random.Generator]) -> list:
    """One signal per random generator, batched when the generator knows how.

    :param generator: the reference generator.
    :param rngs: the generators, one per env.
    """
    batch = getattr(generator, "sample_many", None)
    if batch is not None:
        return list(batch(rngs))
    return [generator.sample(rng) for rng in rngs]


#: The named generators accepted by ``SafeExoEnv(reference=...)``.
REFERENCES: dict[str, ReferenceGenerator] = {
    "paper": PaperReference(),
    "multisine": MultiSineReference(),
    "steps": StepsReference(),
}


def make_reference(reference: str | ReferenceGenerator) -> ReferenceGenerator:
    """Resolve a name from :data:`REFERENCES` or pass a generator object through.

    :param reference: a name of :data:`REFERENCES` or a generator object.
    :raises EnvConfigError: for an unknown name, or an object without a finite
        ``bound > 0`` and ``sample(rng)``.
    """
    if isinstance(reference, str):
        try:
            return REFERENCES[reference]
        except KeyError:
            raise EnvConfigError(
                f"reference must be one of {sorted(REFERENCES)} or a generator object, "
                f"got {reference!r}"
            ) from None
    if isinstance(reference, ReferenceGenerator):
        bound = reference.bound
        _check_number("reference.bound", bound)
        return reference
    raise EnvConfigError(
        f"reference must be a name in {sorted(REFERENCES)} or an object with `bound` and "
        f"`sample(rng)`, got {reference!r}"
    )
