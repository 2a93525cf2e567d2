"""Reference generators, and the point of the default: unsafe to track, still trackable safely."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safe_exo_env  # noqa: F401
from safe_exo_env.errors import EnvConfigError
from safe_exo_env.references import (
    REFERENCES,
    MultiSineReference,
    PaperReference,
    StepsReference,
    make_reference,
)

T20 = np.linspace(0.0, 20.0, 20001)


def test_paper_reference_is_the_papers_sine_and_draws_nothing() -> None:
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    sig = REFERENCES["paper"].sample(rng)
    assert rng.bit_generator.state == state
    np.testing.assert_allclose(sig(T20), 1.2 * np.sin(0.05 * 2 * np.pi * T20), atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_multisine_episode_properties(seed: int) -> None:
    gen = MultiSineReference()
    sig = gen.sample(np.random.default_rng(seed))
    r = sig(T20)
    assert 0.7 - 1e-3 <= np.abs(r).max() <= 1.3 + 1e-12  # peak over the first 20 s
    early = T20 < 2.0  # fades in from rest over 2 s: |r| <= smoothstep(t / 2) Σ|A|
    assert r[0] == 0.0
    assert np.all(np.abs(r[early]) <= 3 * (T20[early] / 2) ** 2 * sig.amplitudes.sum() + 1e-15)
    assert np.all((sig.frequencies >= 0.02) & (sig.frequencies <= 0.12))
    assert np.abs(sig(np.linspace(0, 500, 50001))).max() <= gen.bound  # clipped for all t
    # Slow: the rate never exceeds what a 0.12 Hz sine of the peak amplitude could ask for,
    # plus the fade-in.
    rate = np.abs(np.diff(r) / np.diff(T20)).max()
    assert rate <= 2 * np.pi * 0.12 * sig.amplitudes.sum() + 1.5 * np.abs(r).max() / 2.0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_steps_episode_properties(seed: int) -> None:
    gen = StepsReference()
    sig = gen.sample(np.random.default_rng(seed))
    r = sig(T20)
    assert r[0] == 0.0 and 0.7 - 1e-12 <= np.abs(r).max() <= 1.3 + 1e-12
    assert np.all(np.diff(sig.times) >= 2.0) and np.all(np.diff(sig.times) <= 6.0)
    jumps = np.abs(np.diff(sig.levels)).max()
    assert np.abs(np.diff(r) / np.diff(T20)).max() <= 1.5 * jumps / gen.ramp + 1e-9
    # Between ramps the level is held exactly.
    held = np.all(np.abs(T20[:, None] - sig.times[None, :] - 0.5) > 0.5 + 1e-3, axis=1)
    levels = np.round(r[held], 12)
    assert len(np.unique(levels)) <= len(sig.levels)


def test_about_half_the_default_episodes_ask_for_an_unsafe_force() -> None:
    rng = np.random.default_rng(0)
    gen = MultiSineReference()
    peaks = np.array([np.abs(gen.sample(rng)(T20[::10])).max() for _ in range(400)])
    assert 0.4 <= (peaks > 1.0).mean() <= 0.6  # peak uniform in [0.7, 1.3]


def test_reference_arguments_are_validated() -> None:
    with pytest.raises(EnvConfigError, match="frequency_range"):
        MultiSineReference(frequency_range=(0.2, 0.1))
    with pytest.raises(EnvConfigError, match="peak_range"):
        StepsReference(peak_range=(-1.0, 1.0))
    for not_a_pair in (0.5, (0.1,), ("0.1", "0.2"), None):
        with pytest.raises(EnvConfigError, match="dwell_range must be a finite range"):
            StepsReference(dwell_range=not_a_pair)
    with pytest.raises(EnvConfigError, match="amplitude"):
        PaperReference(amplitude=float("inf"))
    with pytest.raises(EnvConfigError, match="sawtooth"):
        make_reference("sawtooth")
    custom = StepsReference(dwell_range=(1.0, 1.5))
    assert make_reference(custom) is custom
    env = gym.make("SafeExo-v0", reference=custom)
    assert env.observation_space.high[2] == np.float32(1.3)


@pytest.mark.parametrize(
    ("cls", "field", "zero"),
    [
        (PaperReference, "amplitude", False),
        (PaperReference, "frequency", False),
        (MultiSineReference, "fade_in", True),
        (MultiSineReference, "window", False),
        (StepsReference, "ramp", False),
        (StepsReference, "window", False),
    ],
)
def test_number_arguments_name_the_field_and_the_bound(cls, field, zero) -> None:
    for bad in (float("nan"), float("inf"), -1.0, "1.0", None, *(() if zero else (0.0,))):
        with pytest.raises(
            EnvConfigError, match=f"{field} must be finite and {'>=' if zero else '>'} 0"
        ):
            cls(**{field: bad})
    assert getattr(cls(**{field: 0.0 if zero else 0.5}), field) == (0.0 if zero else 0.5)


class _Unbounded(StepsReference):
    @property
    def bound(self) -> float:
        return 0.0


def test_a_generator_object_needs_a_positive_bound() -> None:
    with pytest.raises(EnvConfigError, match=r"reference\.bound must be finite and > 0, got 0\.0"):
        make_reference(_Unbounded())


def _pi_episodes(clip: float | None, n: int = 100, seed: int = 0) -> dict:
    """A PI tracker of the observed reference (optionally clipped to ±clip), no shield."""
    venv = gym.make_vec("SafeExo-v0", num_envs=n)
    obs, _ = venv.reset(seed=seed)
    dt, integ = venv.unwrapped.dt, np.zeros(n)
    broke, sq = np.zeros(n, dtype=bool), np.zeros(n)
    for _ in range(1000):
        ref = obs[:, 2].astype(float)
        if clip is not None:
            ref = np.clip(ref, -clip, clip)
        e = ref - obs[:, 0]
        u = 4.0 * e + 8.0 * integ
        windup = (np.abs(u) > 1.2) & (np.sign(u) == np.sign(e))
        integ = np.where(windup, integ, integ + e * dt)
        obs, _, _, trunc, info = venv.step((np.clip(u, -1.2, 1.2) / 1.2)[:, None])
        broke |= info["violations"]["force"]
        sq += info["tracking_error"] ** 2
    assert trunc.all()
    return {"share": broke.mean(), "rmse": np.sqrt(sq / 1000).mean()}


def test_default_reference_is_unsafe_to_track_yet_trackable_safely() -> None:
    unsafe = _pi_episodes(clip=None)
    safe = _pi_episodes(clip=0.95)
    assert unsafe["share"] >= 0.3  # a plain tracker breaks |y| <= 1 in a sizeable share
    assert safe["share"] <= 0.05
    assert safe["rmse"] <= 1.25 * unsafe["rmse"]  # ... at little cost in tracking
