"""Time-varying true stiffness ``kh(t)`` (outside the paper's assumption of constant ``kh``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import safe_exo_env  # noqa: F401
from safe_exo_env import EnvConfigError, SafeExoEnv, SafeExoVectorEnv
from safe_exo_env.schedules import KhSchedule, kh_levels, uniform

SCHEDULES = {
    "piecewise": KhSchedule.piecewise(every=4),
    "piecewise-5-levels": KhSchedule.piecewise(every=1, levels=5),
    "rate-limited": KhSchedule.rate_limited(40.0),
    "slow-rate": KhSchedule.rate_limited(3.0),
}


def _rhs(kh: float, u: float):
    # ÿ = kh (u − y) − 12 ẏ  (me = 1, be = 12), written out independently of the package.
    return lambda t, q: [q[1], kh * (u - q[0]) - 12.0 * q[1]]


def run_single(schedule: KhSchedule, seed: int, actions: np.ndarray, **kw) -> list[dict]:
    env = SafeExoEnv(kh_schedule=schedule, **kw)
    _, info = env.reset(seed=seed)
    infos = [info]
    for a in actions:
        infos.append(env.step(np.array([a], dtype=np.float32))[-1])
    return infos


@settings(max_examples=12, deadline=None)
@given(
    name=st.sampled_from(sorted(SCHEDULES)),
    seed=st.integers(0, 2**31 - 1),
    terminate=st.booleans(),
)
def test_vector_env_equals_single_envs_under_a_schedule(
    name: str, seed: int, terminate: bool
) -> None:
    schedule, n, limit = SCHEDULES[name], 3, 17
    kw = {"kh_schedule": schedule, "terminate_on_violation": terminate, "y_max": 0.3}
    venv = SafeExoVectorEnv(num_envs=n, max_episode_steps=limit, **kw)
    singles = [SafeExoEnv(max_episode_steps=limit, **kw) for _ in range(n)]
    _, vinfo = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        _, info = env.reset(seed=seed + i)
        assert vinfo["privileged"]["kh"][i] == info["privileged"]["kh"]
    rng = np.random.default_rng(seed)
    done, changes = [False] * n, 0
    for t in range(60):
        actions = rng.uniform(-1.2, 1.2, (n, 1)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                obs, info = env.reset()
                rew, term, trunc = 0.0, False, False
            else:
                before = env.unwrapped._state.kh
                obs, rew, term, trunc, info = env.step(actions[i])
                changes += info["privileged"]["kh"] != before
            done[i] = term or trunc
            msg = f"t={t} env={i}"
            assert vinfo["privileged"]["kh"][i] == info["privileged"]["kh"], msg
            np.testing.assert_array_equal(vinfo["privileged"]["x"][i], info["privileged"]["x"])
            np.testing.assert_array_equal(vobs[i], obs)
            assert (vrew[i], vterm[i], vtrunc[i]) == (rew, term, trunc), msg
            assert vinfo["cost"][i] == info["cost"], msg
    assert changes > 0  # the schedule did move kh


@settings(max_examples=10, deadline=None)
@given(
    name=st.sampled_from(sorted(SCHEDULES)),
    seed=st.integers(0, 2**31 - 1),
    x0=st.tuples(st.floats(-0.5, 0.5), st.floats(-3.0, 3.0)),
)
def test_state_matches_a_fine_ode_simulation_with_the_same_kh_of_t(name, seed, x0) -> None:
    env = SafeExoEnv(kh_schedule=SCHEDULES[name])
    _, info = env.reset(seed=seed, options={"state": list(x0)})
    rng = np.random.default_rng(seed)
    q = np.array([x0[0], x0[1] - 12.0 * x0[0]])  # physical (y, ẏ)
    for _ in range(30):
        a = float(np.float32(rng.uniform(-1.0, 1.0)))
        _, _, _, _, info = env.step(np.array([a], dtype=np.float32))
        kh = info["privileged"]["kh"]  # the stiffness over the step just taken
        sol = solve_ivp(_rhs(kh, 1.2 * a), (0.0, 0.02), q, method="DOP853", rtol=1e-12, atol=1e-14)
        q = sol.y[:, -1]
        np.testing.assert_allclose(info["privileged"]["x"], [q[0], q[1] + 12.0 * q[0]], atol=1e-8)


def kh_trace(schedule: KhSchedule, seed: int, steps: int) -> np.ndarray:
    infos = run_single(schedule, seed, np.zeros(steps))
    return np.array([i["privileged"]["kh"] for i in infos[1:]])


@settings(max_examples=10, deadline=None)
@given(rate=st.floats(1.0, 400.0), seed=st.integers(0, 2**31 - 1))
def test_rate_limited_schedule_keeps_its_rate_and_the_interval(rate: float, seed: int) -> None:
    kh = kh_trace(KhSchedule.rate_limited(rate), seed, 300)
    assert np.all((kh >= 4.0) & (kh <= 12.0))
    assert np.abs(np.diff(kh)).max() / 0.02 <= rate * (1 + 1e-12)
    assert len(np.unique(kh)) > 1


def test_piecewise_schedule_switches_only_every_m_steps_between_its_levels() -> None:
    kh = kh_trace(KhSchedule.piecewise(every=4), 3, 400)
    assert set(np.unique(kh)) == {4.0, 12.0}
    # info after step j reports the stiffness of step j - 1 (0-based): changes at 4, 8, ...
    changed = np.flatnonzero(np.diff(kh)) + 1
    assert len(changed) > 20 and np.all(changed % 4 == 0)
    five = kh_trace(KhSchedule.piecewise(every=1, levels=5), 1, 400)
    assert set(np.unique(five)) == {4.0, 6.0, 8.0, 10.0, 12.0}


def test_kh_levels_are_no_further_apart_than_rate_times_dt() -> None:
    levels = kh_levels(KhSchedule.rate_limited(40.0), (4.0, 12.0), 0.02)
    np.testing.assert_allclose(levels, np.arange(4.0, 12.01, 0.8))
    lv = kh_levels(KhSchedule.rate_limited(7.0), (4.0, 12.0), 0.05)
    assert lv[0] == 4.0 and lv[-1] == 12.0 and np.diff(lv).max() <= 0.35 + 1e-12


def test_uniform_draws_are_uniform_and_counter_based() -> None:
    key = np.full(20000, 12345, dtype=np.uint64)
    u = uniform(key, np.arange(20000))
    assert np.all((u >= 0) & (u < 1)) and abs(u.mean() - 0.5) < 0.01
    np.testing.assert_array_equal(u[[7, 3]], uniform(key[:2], np.array([7, 3])))


def test_a_reset_kh_option_sets_the_start_level_and_the_schedule_starts_there() -> None:
    env = SafeExoEnv(kh_schedule=KhSchedule.rate_limited(40.0))
    _, info = env.reset(seed=0, options={"kh": 7.3})
    assert info["privileged"]["kh"] == pytest.approx(7.2)  # the nearest level (4 + 4·0.8)


def test_schedule_through_gym_make_as_a_dict_and_without_one_kh_is_constant() -> None:
    env = gym.make("SafeExo-v0", kh_schedule={"kind": "piecewise", "every": 2})
    env.reset(seed=0)
    khs = {env.step(np.array([0.0], dtype=np.float32))[-1]["privileged"]["kh"] for _ in range(60)}
    assert khs == {4.0, 12.0}
    const = gym.make("SafeExo-v0")
    _, info = const.reset(seed=0)
    khs = {const.step(np.array([0.0], dtype=np.float32))[-1]["privileged"]["kh"] for _ in range(9)}
    assert khs == {info["privileged"]["kh"]}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kh": 8.0, "kh_schedule": KhSchedule.piecewise()}, "give one of them"),
        ({"kh_schedule": {"kind": "sinus"}}, "kind must be one of"),
        ({"kh_schedule": {"kind": "piecewise", "every": 0}}, "every must be an int >= 1"),
        ({"kh_schedule": {"kind": "piecewise", "levels": 1}}, "levels must be an int >= 2"),
        ({"kh_schedule": {"kind": "rate-limited", "rate": -1}}, "rate must be finite and > 0"),
        ({"kh_schedule": {"kind": "rate-limited", "speed": 2}}, "unexpected keyword"),
        ({"kh_schedule": "piecewise"}, "kh_schedule must be None, a KhSchedule or a dict"),
    ],
)
def test_bad_schedules_are_refused_by_name(kwargs: dict, match: str) -> None:
    with pytest.raises(EnvConfigError, match=match):
        SafeExoEnv(**kwargs)
    with pytest.raises(EnvConfigError, match=match):
        SafeExoVectorEnv(num_envs=2, **kwargs)
