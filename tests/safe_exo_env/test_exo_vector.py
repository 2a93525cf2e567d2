"""The native vector env gives the numbers of N single envs seeded seed, seed + 1, ..."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from hypothesis import given, settings
from hypothesis import strategies as st

import safe_exo_env  # noqa: F401
from safe_exo_env import InvalidActionError, InvalidResetOptionError, SafeExoEnv, SafeExoVectorEnv
from safe_exo_env.errors import EnvConfigError

KEYS = ("cost", "episode_cost", "episode_violating_steps", "y", "ref", "tracking_error")


def compare_with_singles(
    kwargs: dict, num: int, limit: int, steps: int, seed: int, actions_hi: float = 1.3
) -> dict:
    """Step the vector env and ``num`` single envs side by side (NEXT_STEP autoreset)."""
    venv = gym.make_vec("SafeExo-v0", num_envs=num, max_episode_steps=limit, **kwargs)
    assert isinstance(venv.unwrapped, SafeExoVectorEnv)
    singles = [gym.make("SafeExo-v0", max_episode_steps=limit, **kwargs) for _ in range(num)]
    vobs, vinfo = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        obs, info = env.reset(seed=seed + i)
        np.testing.assert_array_equal(vobs[i], obs)
        assert vinfo["privileged"]["kh"][i] == info["privileged"]["kh"]
    rng = np.random.default_rng(seed)
    done = [False] * num
    clocks = [0] * num  # steps since each sub-env's episode began
    seen = {"resets": 0, "cost": 0.0, "desync": False}
    for t in range(steps):
        actions = rng.uniform(-actions_hi, actions_hi, (num, 1)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                obs, info = env.reset()
                rew, term, trunc = 0.0, False, False
                seen["resets"] += 1
            else:
                obs, rew, term, trunc, info = env.step(actions[i])
            clocks[i] = 0 if done[i] else clocks[i] + 1
            done[i] = term or trunc
            msg = f"t={t} env={i}"
            np.testing.assert_allclose(vobs[i], obs, rtol=0, atol=1e-6, err_msg=msg)
            assert vrew[i] == pytest.approx(rew, abs=1e-12), msg
            assert (vterm[i], vtrunc[i]) == (term, trunc), msg
            for key in KEYS:
                assert vinfo[key][i] == pytest.approx(info[key], abs=1e-10), f"{msg} {key}"
            for key, flag in info["violations"].items():
                assert vinfo["violations"][key][i] == flag, f"{msg} {key}"
            np.testing.assert_allclose(
                vinfo["privileged"]["x"][i],
                info["privileged"]["x"],
                rtol=0,
                atol=1e-10,
                err_msg=msg,
            )
            assert vinfo["privileged"]["kh"][i] == info["privileged"]["kh"]
            seen["cost"] += info["cost"]
        seen["desync"] |= len(set(clocks)) > 1
    return seen


def test_vector_env_equals_single_envs_across_autoresets() -> None:
    seen = compare_with_singles({}, num=4, limit=30, steps=100, seed=7)
    assert seen["resets"] == 4 * 3 and seen["cost"] > 0  # saturation costs at least


def test_vector_env_equals_single_envs_with_history_and_violations() -> None:
    seen = compare_with_singles(
        {"history": 3, "reference": "steps", "y_max": 0.2}, num=3, limit=25, steps=70, seed=1
    )
    assert seen["cost"] > 10


def test_vector_env_equals_single_envs_when_episodes_end_at_different_steps() -> None:
    # Terminating at the first violation desynchronises the sub-envs' episode clocks.
    seen = compare_with_singles(
        {"terminate_on_violation": True, "y_max": 0.05},
        num=4,
        limit=60,
        steps=150,
        seed=3,
        actions_hi=1.0,
    )
    assert seen["desync"] and seen["resets"] > 4


def test_native_vector_env_equals_gymnasium_sync_vector_env() -> None:
    kw = {"num_envs": 3, "max_episode_steps": 20, "reference": "paper"}
    native = gym.make_vec("SafeExo-v0", **kw)
    sync = gym.make_vec("SafeExo-v0", vectorization_mode="sync", **kw)
    assert native.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    o1, _ = native.reset(seed=5)
    o2, _ = sync.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        o1, r1, _, tr1, i1 = native.step(a)
        o2, r2, _, tr2, i2 = sync.step(a)
        np.testing.assert_allclose(o1, o2, atol=1e-6)
        np.testing.assert_allclose(r1, r2, atol=1e-12)
        np.testing.assert_array_equal(tr1, tr2)
        np.testing.assert_allclose(i1["privileged"]["x"], i2["privileged"]["x"], atol=1e-10)


def test_vector_reference_tables_extend_without_truncation() -> None:
    venv = SafeExoVectorEnv(num_envs=2, max_episode_steps=None, reference="paper")
    venv.reset(seed=0)
    for _ in range(1100):
        *_, trunc, info = venv.step(np.zeros((2, 1), dtype=np.float32))
        assert not trunc.any()
    t = 1100 * venv.dt
    np.testing.assert_allclose(info["ref"], 1.2 * np.sin(0.05 * 2 * np.pi * t), atol=1e-9)


def test_vector_reset_options_set_state_and_stiffness() -> None:
    venv = SafeExoVectorEnv(num_envs=3)
    _, info = venv.reset(seed=0, options={"kh": 6.0, "state": [0.2, 3.0]})
    np.testing.assert_array_equal(info["privileged"]["kh"], [6.0] * 3)
    np.testing.assert_array_equal(info["privileged"]["x"], [[0.2, 3.0]] * 3)
    states = np.array([[0.1, 0.0], [0.0, 1.0], [-0.3, 2.0]])
    obs, info = venv.reset(options={"kh": [4.0, 8.0, 12.0], "state": states})
    np.testing.assert_array_equal(info["privileged"]["kh"], [4.0, 8.0, 12.0])
    np.testing.assert_array_equal(info["privileged"]["x"], states)
    np.testing.assert_allclose(obs[:, 0], states[:, 0], atol=1e-7)
    # The kh option leaves the random references untouched, as in the single env.
    o_a, _ = SafeExoVectorEnv(num_envs=2).reset(seed=4, options={"kh": 5.0})
    o_b, _ = SafeExoVectorEnv(num_envs=2).reset(seed=4)
    np.testing.assert_array_equal(o_a, o_b)
    o_c, _ = SafeExoVectorEnv(num_envs=2).reset(seed=[4, 5])
    np.testing.assert_array_equal(o_a, o_c)


@pytest.mark.parametrize(
    ("options", "needle"),
    [
        ({"kh": [4.0, 5.0]}, "shape (3,)"),
        ({"kh": [4.0, 5.0, 13.0]}, "options['kh'][2]"),
        ({"state": np.zeros((2, 2))}, "shape (2,) or (3, 2)"),
        ({"state": [[0.0, 0.0], [0.0, np.nan], [0.0, 0.0]]}, "options['state'][1]"),
        ({"gain": 1.0}, "gain"),
    ],
)
def test_vector_bad_reset_options_raise(options: dict, needle: str) -> None:
    with pytest.raises(InvalidResetOptionError) as exc:
        SafeExoVectorEnv(num_envs=3).reset(seed=0, options=options)
    assert needle in str(exc.value)


def test_vector_bad_actions_raise_before_touching_the_state() -> None:
    venv = SafeExoVectorEnv(num_envs=3)
    venv.reset(seed=0, options={"state": [0.1, 1.0]})
    bad = np.array([[0.1], [np.nan], [0.2]], dtype=np.float32)
    with pytest.raises(InvalidActionError, match=r"sub-envs \[1\]"):
        venv.step(bad)
    with pytest.raises(InvalidActionError, match="shape"):
        venv.step(np.zeros((2, 1)))
    _, _, _, _, info = venv.step(np.zeros((3, 1)))
    twin = SafeExoVectorEnv(num_envs=3)
    twin.reset(seed=0, options={"state": [0.1, 1.0]})
    _, _, _, _, info_twin = twin.step(np.zeros((3, 1)))
    np.testing.assert_array_equal(info["privileged"]["x"], info_twin["privileged"]["x"])
    with pytest.raises(EnvConfigError, match="num_envs"):
        SafeExoVectorEnv(num_envs=0)
    with pytest.raises(EnvConfigError, match="unknown"):
        SafeExoVectorEnv(num_envs=2, stiffness=3.0)


def test_vector_saturation_is_flagged_per_sub_env() -> None:
    venv = SafeExoVectorEnv(num_envs=3)
    venv.reset(seed=0)
    obs, _, _, _, info = venv.step(np.array([[1.5], [0.5], [-2.0]], dtype=np.float32))
    np.testing.assert_array_equal(info["violations"]["actuator"], [True, False, True])
    np.testing.assert_array_equal(info["cost"], [1.0, 0.0, 1.0])
    np.testing.assert_array_equal(obs[:, 1], [1.0, 0.5, -1.0])
    assert venv.shield_interface().u_max == 1.2


@settings(max_examples=12, deadline=None)
@given(
    num=st.integers(1, 5),
    seed=st.integers(0, 2**16),
    kwargs=st.sampled_from(
        [
            {},
            {"history": 2, "reference": "steps"},
            {"y_max": 0.3, "terminate_on_violation": True},
            {"kh_range": (5.0, 9.0), "dt": 0.05, "reference": "paper"},
        ]
    ),
)
def test_single_and_vector_env_run_one_core_bit_for_bit(num, seed, kwargs) -> None:
    """N single envs and the vector env, same seeds and actions: the same numbers exactly.

    Both run the functions of ``safe_exo_env.functional`` and ``safe_exo_env.dynamics``, the
    single env on Python floats and the vector env on arrays, so nothing may differ, not even in
    the last bit: observations, rewards, costs, violations, terminations, truncations, states.
    """
    limit = 12
    venv = SafeExoVectorEnv(num_envs=num, max_episode_steps=limit, **kwargs)
    singles = [SafeExoEnv(max_episode_steps=limit, **kwargs) for _ in range(num)]
    vobs, vinfo = venv.reset(seed=seed)
    obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(singles)])
    np.testing.assert_array_equal(vobs, obs)
    rng = np.random.default_rng(seed)
    done = [False] * num
    for _ in range(40):
        actions = rng.uniform(-1.4, 1.4, (num, 1))
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                obs, info = env.reset()
                rew, term, trunc = 0.0, False, False
            else:
                obs, rew, term, trunc, info = env.step(actions[i])
            done[i] = term or trunc
            assert vobs[i].tobytes() == obs.tobytes()
            assert (vrew[i], vterm[i], vtrunc[i]) == (rew, term, trunc)
            assert vinfo["cost"][i] == info["cost"]
            assert vinfo["episode_cost"][i] == info["episode_cost"]
            assert {k: bool(v[i]) for k, v in vinfo["violations"].items()} == info["violations"]
            assert vinfo["privileged"]["x"][i].tolist() == info["privileged"]["x"].tolist()
            assert vinfo["tracking_error"][i] == info["tracking_error"]
