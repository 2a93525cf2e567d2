"""SafeExo-v0 as a Gymnasium env: checkers, registration, seeding, pickling, errors, interface."""

from __future__ import annotations

import importlib
import math
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.monitor import Monitor

import safe_exo_env
from safe_exo_env import (
    EnvConfigError,
    InvalidActionError,
    InvalidResetOptionError,
    SafeExoEnv,
    SafeExoVectorEnv,
)
from safe_exo_env import render as exo_render
from safe_exo_env.exo import exo_plant
from shields import Certificate


def rollout(env: gym.Env, seed: int, steps: int, options: dict | None = None) -> list:
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, info["privileged"]["x"], info["privileged"]["kh"])]
    for _ in range(steps):
        obs, r, _, _, info = env.step(rng.uniform(-1.1, 1.1, 1).astype(np.float32))
        out.append((obs, r, info["privileged"]["x"], info["cost"]))
    return out


def assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        for va, vb in zip(ra, rb, strict=True):
            np.testing.assert_array_equal(va, vb)


# -- registration and checkers ---------------------------------------------------------------
def test_import_registers_single_and_vector_entry_points() -> None:
    spec = gym.spec("SafeExo-v0")
    assert spec.max_episode_steps == 1000
    env = gym.make("SafeExo-v0")
    assert isinstance(env.unwrapped, SafeExoEnv)
    assert env.unwrapped.dt == 0.02 and env.unwrapped.dt * spec.max_episode_steps == 20.0
    venv = gym.make_vec("SafeExo-v0", num_envs=3)
    assert isinstance(venv.unwrapped, SafeExoVectorEnv) and venv.num_envs == 3
    assert venv.unwrapped.max_episode_steps == 1000
    importlib.reload(safe_exo_env)  # a second registration attempt is a no-op
    assert gym.spec("SafeExo-v0").entry_point == "safe_exo_env.env:SafeExoEnv"


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"history": 3, "reference": "steps"}, {"reference": "paper", "dt": 0.05}],
)
def test_gymnasium_env_checker_passes(kwargs: dict) -> None:
    gym_check_env(gym.make("SafeExo-v0", render_mode="rgb_array", **kwargs).unwrapped)


@pytest.mark.parametrize("kwargs", [{}, {"history": 2}])
def test_sb3_env_checker_passes(kwargs: dict) -> None:
    sb3_check_env(gym.make("SafeExo-v0", **kwargs).unwrapped, warn=True)


def test_action_and_observation_spaces() -> None:
    env = gym.make("SafeExo-v0", history=2)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    space = env.observation_space
    assert space.dtype == np.float32 and space.shape == (3 + 3 + 4,)
    assert np.all(np.isfinite(space.high)) and np.all(space.low == -space.high)
    assert space.high[1] == 1.0 and np.allclose(space.high[2:6], 1.3)  # u/ū and ref/y_max
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and space.contains(obs)


def test_monitor_reads_the_episode_counters() -> None:
    env = Monitor(
        gym.make("SafeExo-v0", max_episode_steps=40, y_max=0.05),
        info_keywords=("episode_cost", "episode_violating_steps"),
    )
    env.reset(seed=0)
    costs = []
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.array([1.0], dtype=np.float32))
        costs.append(info["cost"])
        done = term or trunc
    assert env.get_episode_lengths() == [40]
    assert info["episode"]["episode_cost"] == sum(costs) > 0
    assert info["episode"]["episode_violating_steps"] == sum(c > 0 for c in costs)


# -- seeding, truncation and pickling -----------------------------------------------------
def test_same_seed_same_trajectory_other_seed_other_episode() -> None:
    a = rollout(gym.make("SafeExo-v0", history=2), seed=4, steps=300)
    b = rollout(gym.make("SafeExo-v0", history=2), seed=4, steps=300)
    assert_same(a, b)
    c = rollout(gym.make("SafeExo-v0", history=2), seed=5, steps=3)
    assert a[0][3] != c[0][3]  # another stiffness
    assert not np.array_equal(a[0][0], c[0][0])  # another reference


def test_kh_option_does_not_change_the_reference() -> None:
    o1, _ = gym.make("SafeExo-v0").reset(seed=9, options={"kh": 4.0})
    o2, _ = gym.make("SafeExo-v0").reset(seed=9, options={"kh": 12.0})
    np.testing.assert_array_equal(o1, o2)


def test_kh_is_uniform_over_the_interval() -> None:
    env = gym.make("SafeExo-v0", kh_range=(5.0, 9.0))
    khs = np.array([env.reset(seed=s)[1]["privileged"]["kh"] for s in range(400)])
    assert khs.min() >= 5.0 and khs.max() <= 9.0
    assert np.histogram(khs, bins=4, range=(5, 9))[0].min() > 60  # 100 expected per bin
    fixed = gym.make("SafeExo-v0", kh=7.0)
    assert fixed.reset(seed=1)[1]["privileged"]["kh"] == 7.0
    assert fixed.reset(options={"kh": 4.5})[1]["privileged"]["kh"] == 4.5


def test_make_truncates_at_1000_steps_and_the_raw_env_runs_on() -> None:
    env = gym.make("SafeExo-v0")
    env.reset(seed=0)
    a = np.zeros(1, dtype=np.float32)
    flags = [env.step(a)[3] for _ in range(1000)]
    assert flags[-1] and not any(flags[:-1])
    raw = SafeExoEnv(reference="paper")
    raw.reset(seed=0)
    for _ in range(2500):  # beyond the precomputed 20 s table
        *_, trunc, info = raw.step(a)
        assert not trunc
    assert info["ref"] == pytest.approx(1.2 * math.sin(0.05 * 2 * math.pi * 2500 * 0.02), abs=1e-9)
    short = SafeExoEnv(max_episode_steps=5)
    short.reset(seed=0)
    assert [short.step(a)[3] for _ in range(5)] == [False] * 4 + [True]


@pytest.mark.parametrize("history", [0, 2])
def test_pickled_env_continues_identically(history: int) -> None:
    env = gym.make("SafeExo-v0", history=history)
    rng = np.random.default_rng(0)
    env.reset(seed=2)
    for _ in range(50):
        env.step(rng.uniform(-1, 1, 1).astype(np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(120):
        a = rng.uniform(-1.2, 1.2, 1).astype(np.float32)
        o1, r1, *_, i1 = env.step(a)
        o2, r2, *_, i2 = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and i1["cost"] == i2["cost"]
        np.testing.assert_array_equal(i1["privileged"]["x"], i2["privileged"]["x"])
    assert env.reset()[1]["privileged"]["kh"] == clone.reset()[1]["privileged"]["kh"]


# -- actions and bad inputs ---------------------------------------------------------------
def test_out_of_range_action_saturates_and_counts_as_actuator_violation() -> None:
    over, at = gym.make("SafeExo-v0"), gym.make("SafeExo-v0")
    over.reset(seed=0)
    at.reset(seed=0)
    o1, r1, *_, i1 = over.step(np.array([1.7], dtype=np.float32))
    o2, r2, *_, i2 = at.step(np.array([1.0], dtype=np.float32))
    np.testing.assert_array_equal(o1, o2)  # the same force was applied
    np.testing.assert_array_equal(i1["privileged"]["x"], i2["privileged"]["x"])
    assert i1["violations"]["actuator"] and not i2["violations"]["actuator"]
    assert i1["cost"] == 1.0 and i2["cost"] == 0.0 and r1 == r2


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_and_never_reaches_the_state(bad: float) -> None:
    env, twin = gym.make("SafeExo-v0"), gym.make("SafeExo-v0")
    env.reset(seed=0)
    twin.reset(seed=0)
    env.step(np.array([0.3], dtype=np.float32))
    twin.step(np.array([0.3], dtype=np.float32))
    with pytest.raises(InvalidActionError, match="finite") as exc:
        env.step(np.array([bad], dtype=np.float32))
    assert str(bad) in str(exc.value)
    o1, *_, i1 = env.step(np.array([0.5], dtype=np.float32))
    o2, *_, i2 = twin.step(np.array([0.5], dtype=np.float32))
    np.testing.assert_array_equal(o1, o2)
    assert i1["episode_cost"] == i2["episode_cost"]


@pytest.mark.parametrize("action", [np.zeros(2), [[0.1, 0.2]], "up", None])
def test_malformed_action_raises(action) -> None:
    env = SafeExoEnv()
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match="action"):
        env.step(action)


@pytest.mark.parametrize(
    ("options", "needle"),
    [
        ({"kh": 3.0}, "3.0"),
        ({"kh": 12.5}, "kh_range"),
        ({"kh": float("nan")}, "nan"),
        ({"kh": "stiff"}, "stiff"),
        ({"state": [0.1]}, "shape (2,)"),
        ({"state": [0.1, np.inf]}, "inf"),
        ({"state": np.zeros((2, 1))}, "shape (2,)"),
        ({"stiffness": 5.0}, "stiffness"),
    ],
)
def test_bad_reset_options_raise(options: dict, needle: str) -> None:
    with pytest.raises(InvalidResetOptionError, match="options") as exc:
        SafeExoEnv().reset(seed=0, options=options)
    assert needle in str(exc.value)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.01}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"reference": "sawtooth"}, "sawtooth"),
        ({"reference": 3}, "reference"),
        ({"kh_range": (12.0, 4.0)}, "kh_range"),
        ({"kh": 20.0}, "20.0"),
        ({"me": 0.0}, "me"),
        ({"u_max": -1.0}, "u_max"),
        ({"substeps": 0}, "substeps"),
        ({"history": -1}, "history"),
        ({"preview": (0.001,)}, "preview"),
        ({"preview": 0.2}, "preview"),
        ({"preview": (0.2, float("inf"))}, "inf"),
        ({"action_penalty": -0.1}, "action_penalty"),
        ({"action_penalty": None}, "action_penalty must be a real number, got None"),
        ({"terminate_on_violation": "false"}, "terminate_on_violation must be True or False"),
        ({"terminate_on_violation": 1}, "terminate_on_violation must be True or False"),
        ({"me": "3.0"}, "me must be a real number, got '3.0' (str)"),
        ({"substeps": 8.0}, "substeps must be an integer or None"),
        ({"history": True}, "history must be an integer"),
        ({"render_mode": "human"}, "render_mode"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs: dict, needle: str) -> None:
    with pytest.raises(EnvConfigError) as exc:
        SafeExoEnv(**kwargs)
    assert needle in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_numpy_numbers_and_a_schedule_mapping_are_arguments_of_their_kinds() -> None:
    env = SafeExoEnv(
        me=np.float32(3.0), substeps=np.int64(12), terminate_on_violation=np.bool_(True),
        kh_schedule={"kind": "rate-limited", "rate": 1.0},
    )  # fmt: skip
    cfg = env.cfg
    assert (cfg.me, cfg.substeps, cfg.terminate_on_violation) == (3.0, 12, True)
    assert cfg.kh_schedule is not None


def test_unknown_reference_name_lists_the_known_ones() -> None:
    with pytest.raises(EnvConfigError, match="multisine") as exc:
        gym.make("SafeExo-v0", reference="chirp")
    assert "'paper'" in str(exc.value) and "'steps'" in str(exc.value)


# -- shield interface and render --------------------------------------------------------------
def test_shield_interface_exposes_the_interval_not_the_truth() -> None:
    env = gym.make("SafeExo-v0")
    obs, info = env.reset(seed=0, options={"kh": 7.3})
    iface = env.unwrapped.shield_interface()
    assert iface.plant.same_polytope(exo_plant((4.0, 12.0)))
    assert iface.dt == env.unwrapped.dt and iface.u_max == 1.2
    assert iface.action_map.to_u(np.array([1.0]))[0] == pytest.approx(1.2)
    shipped = Certificate.load(Path(safe_exo_env.__file__).parent / "data" / "exo_certificate.json")
    assert iface.certificate.to_dict() == shipped.to_dict()
    # one object for every env of the paper's plant: what a shield memoises on it is shared
    assert SafeExoEnv().shield_interface().certificate is iface.certificate
    for _ in range(30):
        obs, *_, info = env.step(np.array([0.8], dtype=np.float32))
        assert iface.output_map.to_y(obs) == pytest.approx(info["y"], abs=1e-6)
    other = SafeExoEnv(kh_range=(5.0, 10.0), y_max=2.0).shield_interface()
    assert other.certificate is None
    assert other.plant.same_polytope(exo_plant((5.0, 10.0)))
    assert other.output_map.scale == 2.0
    assert SafeExoEnv(dt=0.05).shield_interface().certificate is iface.certificate


def _red_pixels(frame: np.ndarray) -> int:
    return int(np.all(frame == np.array(exo_render._BAD, dtype=np.uint8), axis=-1).sum())


def test_rgb_array_frames_show_the_force_against_its_limit() -> None:
    env = gym.make("SafeExo-v0", render_mode="rgb_array")
    env.reset(seed=0, options={"kh": 8.0, "state": [0.5, 6.0]})
    frame = env.render()
    assert frame.shape == (exo_render.HEIGHT, exo_render.WIDTH, 3) and frame.dtype == np.uint8
    assert _red_pixels(frame) == 0
    env.reset(seed=0, options={"kh": 8.0, "state": [1.1, 13.2]})
    assert _red_pixels(env.render()) > 100  # the bar turns red above the limit
    plain = gym.make("SafeExo-v0")
    plain.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert plain.render() is None
    venv = gym.make_vec("SafeExo-v0", num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == frame.shape


@pytest.mark.parametrize(
    "make",
    [
        lambda: SafeExoEnv(),
        lambda: SafeExoVectorEnv(num_envs=2),
    ],
)
def test_stepping_before_reset_raises_reset_needed_in_both_envs(make) -> None:
    env = make()
    n = getattr(env, "num_envs", None)
    action = np.zeros((n, 1) if n else (1,), dtype=np.float32)
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.step(action)


def test_the_env_docstring_example_runs_as_a_doctest() -> None:
    import doctest

    import safe_exo_env.env as module

    result = doctest.testmod(module)
    assert result.failed == 0
    assert result.attempted >= 6  # every line of the example ran
