"""The native vector env against the contracts of Gymnasium's ``VectorEnv`` and SB3's ``VecEnv``.

Written from the peers' documentation, with their reference implementations run beside ours
as oracles: ``gymnasium.vector.SyncVectorEnv`` of single ``SafeExo-v0`` envs (same seeds, same
actions) in each autoreset mode, and SB3's ``DummyVecEnv`` of single envs under SB3's standard
wrappers. Violations end the episodes (``terminate_on_violation``), so sub-envs finish at
different steps, and a time limit ends the rest.

The documented contract checked here: ``NEXT_STEP`` resets a finished sub-env at the next
``step`` (its action ignored, reward 0, not done); ``SAME_STEP`` resets it within the step and
puts the last observation and info in ``final_obs`` and ``final_info`` (with masks);
``DISABLED`` leaves the reset to ``reset(options={"reset_mask": mask})``, which resets only the
marked sub-envs. SB3: a finished env is reset inside ``step``, its last observation is
``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` marks a time limit.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor, VecNormalize

import safe_exo_env
from agents import SB3VecEnv
from safe_exo_env import SafeExoVectorEnv
from safe_exo_env.errors import InvalidResetOptionError

N = 4
KW: dict[str, Any] = {"y_max": 0.05, "terminate_on_violation": True}
LIMIT = 30


def _pair(mode: AutoresetMode, **kw: Any) -> tuple[SafeExoVectorEnv, SyncVectorEnv]:
    kw = {**KW, **kw}
    ours = SafeExoVectorEnv(N, max_episode_steps=LIMIT, autoreset_mode=mode, **kw)
    ref = SyncVectorEnv(
        [lambda: gym.make("SafeExo-v0", max_episode_steps=LIMIT, **kw) for _ in range(N)],
        autoreset_mode=mode,
    )
    return ours, ref


def _assert_info(ours: dict[str, Any], ref: dict[str, Any], where: str) -> None:
    """Every value ``ref`` holds (where its ``_key`` mask is set) is in ``ours``, masks alike."""
    for key, value in ref.items():
        if key.startswith("_"):
            continue
        mask = ref.get("_" + key)
        if "_" + key in ours:
            np.testing.assert_array_equal(ours["_" + key], mask, err_msg=f"{where} _{key}")
        if isinstance(value, dict):
            _assert_info(ours[key], value, f"{where}.{key}")
            continue
        rows = np.ones(N, dtype=bool) if mask is None else mask
        if key == "final_obs":
            for i in np.flatnonzero(rows):
                np.testing.assert_array_equal(ours[key][i], value[i], err_msg=f"{where} {i}")
            continue
        np.testing.assert_array_equal(
            np.asarray(ours[key])[rows], np.asarray(value)[rows], err_msg=f"{where} {key}"
        )


def _run(mode: AutoresetMode, steps: int = 120, **kw: Any) -> int:
    ours, ref = _pair(mode, **kw)
    assert ours.metadata["autoreset_mode"] is mode
    o, i = ours.reset(seed=5)
    r_o, r_i = ref.reset(seed=5)
    np.testing.assert_array_equal(o, r_o)
    _assert_info(i, r_i, "reset")
    rng = np.random.default_rng(3)
    apart = 0
    for t in range(steps):
        a = rng.uniform(-0.8, 1.0, (N, 1)).astype(np.float32)  # drifts: |y| > 0.05 apart
        got, want = ours.step(a), ref.step(a)
        for x, y, name in zip(got[:4], want[:4], ("obs", "reward", "term", "trunc"), strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"{name} at step {t}")
        assert got[1].shape == got[2].shape == got[3].shape == (N,)
        assert ours.observation_space.contains(got[0]) or not np.isfinite(got[0]).all()
        _assert_info(got[4], want[4], f"step {t}")
        done = got[2] | got[3]
        apart += bool(done.any() and not done.all())
        if mode is AutoresetMode.DISABLED and done.any():
            o, i = ours.reset(options={"reset_mask": done})
            r_o, r_i = ref.reset(options={"reset_mask": done.copy()})
            np.testing.assert_array_equal(o[done], r_o[done])
            _assert_info(i, r_i, f"reset_mask at step {t}")
    return apart


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_native_env_steps_as_sync_vector_env_of_single_envs_in_every_mode(mode) -> None:
    assert _run(mode) >= 3  # episodes ended apart, several times


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_schedules_and_history_conform_in_every_mode(mode) -> None:
    _run(mode, steps=70, kh_schedule={"kind": "piecewise", "every": 4}, history=2)


def test_disabled_mode_refuses_to_step_a_finished_sub_env() -> None:
    ours, _ = _pair(AutoresetMode.DISABLED)
    ours.reset(seed=1)
    a = np.ones((N, 1), dtype=np.float32)  # full force: |y| > 0.05 soon
    for _ in range(LIMIT):
        *_, term, trunc, _ = ours.step(a)
        if (term | trunc).any():
            break
    with pytest.raises(gym.error.ResetNeeded, match="reset_mask"):
        ours.step(a)


@pytest.mark.parametrize(
    "mask",
    [np.ones(3, dtype=bool), np.zeros(N, dtype=bool), np.ones(N, dtype=int), [True] * N],
    ids=["shape", "none-marked", "dtype", "list"],
)
def test_reset_mask_must_be_a_bool_array_marking_some_sub_env(mask) -> None:
    ours, _ = _pair(AutoresetMode.DISABLED)
    ours.reset(seed=0)
    with pytest.raises(InvalidResetOptionError, match="reset_mask"):
        ours.reset(options={"reset_mask": mask})


def test_autoreset_mode_is_validated() -> None:
    with pytest.raises(safe_exo_env.EnvConfigError, match="autoreset_mode"):
        SafeExoVectorEnv(2, autoreset_mode="sometimes")


def _sb3_stack(venv: Any) -> VecCheckNan:
    return VecCheckNan(VecNormalize(VecMonitor(venv), gamma=0.9), raise_exception=True)


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_sb3_wrappers_over_the_native_env_match_a_dummy_vec_env_of_single_envs(mode) -> None:
    ours = _sb3_stack(
        SB3VecEnv(SafeExoVectorEnv(N, max_episode_steps=LIMIT, autoreset_mode=mode, **KW))
    )
    ref = _sb3_stack(
        DummyVecEnv(
            [lambda: gym.make("SafeExo-v0", max_episode_steps=LIMIT, **KW) for _ in range(N)]
        )
    )
    ours.seed(9)
    ref.seed(9)
    np.testing.assert_allclose(ours.reset(), ref.reset(), rtol=0, atol=1e-12)
    rng = np.random.default_rng(4)
    episodes = 0
    for t in range(100):
        a = rng.uniform(-0.8, 1.0, (N, 1)).astype(np.float32)  # drifts: |y| > 0.05 apart
        obs, rew, done, infos = ours.step(a)
        r_obs, r_rew, r_done, r_infos = ref.step(a)
        np.testing.assert_allclose(obs, r_obs, rtol=0, atol=1e-12, err_msg=f"obs at {t}")
        np.testing.assert_allclose(rew, r_rew, rtol=1e-6, err_msg=f"reward at {t}")
        np.testing.assert_array_equal(done, r_done, err_msg=f"dones at {t}")
        for k, (x, y) in enumerate(zip(infos, r_infos, strict=True)):
            assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"], (t, k)
            assert x["cost"] == y["cost"], (t, k)
            assert ("episode" in x) == ("episode" in y), (t, k)
            if "episode" in y:
                episodes += 1
                assert x["episode"]["l"] == y["episode"]["l"]
                assert x["episode"]["r"] == pytest.approx(y["episode"]["r"], rel=1e-6)
                np.testing.assert_allclose(
                    x["terminal_observation"], y["terminal_observation"], rtol=0, atol=1e-12
                )
    assert episodes >= N + 2  # some sub-envs went through several episodes


def test_a_refused_action_at_an_autoreset_step_changes_nothing() -> None:
    ours, _ = _pair(AutoresetMode.NEXT_STEP)
    twin, _ = _pair(AutoresetMode.NEXT_STEP)
    a = np.ones((N, 1), dtype=np.float32)
    for env in (ours, twin):
        env.reset(seed=1)
        while not np.any(env.step(a)[2]):  # full force: some sub-env ends by a violation
            pass
    bad = a.copy()
    bad[0, 0] = np.nan
    with pytest.raises(safe_exo_env.InvalidActionError, match="finite"):
        ours.step(bad)
    for x, y in zip(ours.step(a)[:4], twin.step(a)[:4], strict=True):
        np.testing.assert_array_equal(x, y)  # the same new episodes are drawn
