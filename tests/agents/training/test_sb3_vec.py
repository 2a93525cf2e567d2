"""``agents.SB3VecEnv``: a Gymnasium vector env behaves as SB3's ``DummyVecEnv`` of single envs.

The oracle is SB3's own ``DummyVecEnv`` over N single ``SafeExo-v0`` envs (shielded by
``BarrierShield`` where the vector env is shielded by ``VectorBarrierShield``), seeded alike and
fed the same actions; every step, episode boundaries included, must agree.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.vec_env import DummyVecEnv

import safe_exo_env  # noqa: F401
from agents import SB3VecEnv
from agents.errors import AgentInputError
from agents.training.sb3_vec import split_infos
from shields import BarrierShield, VectorBarrierShield
from shields.report import INFO_KEYS

N = 3


def _single(shielded: bool, **kwargs):
    def build():
        env = gym.make("SafeExo-v0", **kwargs)
        return BarrierShield(env) if shielded else env

    return build


def _assert_same_step(ours, theirs, t: int) -> None:
    obs, rew, done, infos = ours
    obs_d, rew_d, done_d, infos_d = theirs
    np.testing.assert_allclose(obs, obs_d, rtol=0, atol=1e-12, err_msg=f"obs at step {t}")
    np.testing.assert_allclose(rew, rew_d, rtol=1e-6, atol=1e-9, err_msg=f"reward at step {t}")
    np.testing.assert_array_equal(done, done_d, err_msg=f"dones at step {t}")
    for i, (a, b) in enumerate(zip(infos, infos_d, strict=True)):
        assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"], (t, i)
        assert a["cost"] == pytest.approx(b["cost"]), (t, i)
        assert a["violations"] == b["violations"], (t, i)
        assert ("terminal_observation" in a) == ("terminal_observation" in b), (t, i)
        if "terminal_observation" in b:
            np.testing.assert_allclose(a["terminal_observation"], b["terminal_observation"])
        if "shield" in b:
            assert set(a["shield"]) == set(b["shield"])
            for key, value in b["shield"].items():  # at an end: the finished step's report
                assert a["shield"][key] == pytest.approx(value, rel=1e-9, nan_ok=True), (t, key)


def _run_side_by_side(ours: SB3VecEnv, theirs: DummyVecEnv, steps: int, seed: int) -> int:
    ours.seed(seed)
    theirs.seed(seed)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(seed)
    boundaries = 0
    for t in range(steps):
        actions = rng.uniform(-1.0, 1.0, (N, 1)).astype(np.float32)
        ours.step_async(actions)
        theirs.step_async(actions)
        a, b = ours.step_wait(), theirs.step_wait()
        _assert_same_step(a, b, t)
        if b[2].any():
            boundaries += 1
            for i in np.flatnonzero(b[2]):
                assert set(ours.reset_infos[i]) >= {"cost", "y", "ref"}
                assert ours.reset_infos[i]["cost"] == theirs.reset_infos[i]["cost"] == 0.0
                if "shield" in theirs.reset_infos[i]:  # the new episode's reset report
                    for key, value in theirs.reset_infos[i]["shield"].items():
                        assert ours.reset_infos[i]["shield"][key] == value, (t, i, key)
    return boundaries


@pytest.mark.parametrize("shielded", [False, True])
def test_native_next_step_vector_env_matches_single_envs_across_episode_ends(shielded) -> None:
    venv = gym.make_vec(
        "SafeExo-v0", num_envs=N, vectorization_mode="vector_entry_point", max_episode_steps=7
    )
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    ours = SB3VecEnv(VectorBarrierShield(venv) if shielded else venv)
    theirs = DummyVecEnv([_single(shielded, max_episode_steps=7) for _ in range(N)])
    assert _run_side_by_side(ours, theirs, steps=23, seed=4) == 3


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
@pytest.mark.parametrize("shielded", [False, True])
def test_same_step_and_disabled_modes_reset_a_subset_within_the_step(mode, shielded) -> None:
    # a violation ends an episode, so sub-envs finish at different steps
    kwargs = {"max_episode_steps": 40, "terminate_on_violation": True}
    if not shielded:
        kwargs["y_max"] = 0.05
    venv = SyncVectorEnv([_single(False, **kwargs) for _ in range(N)], autoreset_mode=mode)
    ours = SB3VecEnv(VectorBarrierShield(venv) if shielded else venv)
    theirs = DummyVecEnv([_single(shielded, **kwargs) for _ in range(N)])
    assert _run_side_by_side(ours, theirs, steps=90, seed=1) >= 2


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("shielded", [False, True])
def test_native_env_in_every_mode_matches_single_envs_when_episodes_end_apart(
    mode, shielded
) -> None:
    # a violation ends an episode, so sub-envs finish at different steps
    kwargs = {"max_episode_steps": 40, "terminate_on_violation": True}
    if not shielded:
        kwargs["y_max"] = 0.05
    venv = gym.make_vec(
        "SafeExo-v0",
        num_envs=N,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **kwargs,
    )
    assert venv.metadata["autoreset_mode"] is mode
    ours = SB3VecEnv(VectorBarrierShield(venv) if shielded else venv)
    theirs = DummyVecEnv([_single(shielded, **kwargs) for _ in range(N)])
    assert _run_side_by_side(ours, theirs, steps=90, seed=1) >= 2


@pytest.mark.parametrize("shielded", [False, True])
def test_ppo_trains_with_terminate_on_violation_on_the_native_env(shielded) -> None:
    from stable_baselines3 import PPO

    # Unshielded, a random policy breaks |y| <= 0.05 soon, at a different step in each sub-env.
    # The shield prevents every violation, so there the episodes end at the time limit, made to
    # fall apart by restarting sub-env 0 alone early on (through the reset_mask).
    kwargs: dict[str, Any] = {"max_episode_steps": 100} if shielded else {"y_max": 0.05}
    venv = gym.make_vec(
        "SafeExo-v0",
        num_envs=4,
        vectorization_mode="vector_entry_point",
        terminate_on_violation=True,
        **kwargs,
    )
    ours = SB3VecEnv(VectorBarrierShield(venv) if shielded else venv)
    dones: list[np.ndarray] = []

    class Ends:
        def __call__(self, local: dict[str, Any], _: Any) -> bool:
            dones.append(np.array(local["dones"]))
            if shielded and len(dones) == 37:
                first = np.array([True, False, False, False])
                obs, _ = ours.venv.reset(options={"reset_mask": first})
                local["new_obs"][0] = obs[0]  # what PPO sees next
            for done, info in zip(local["dones"], local["infos"], strict=True):
                if done:
                    assert info["terminal_observation"].shape == venv.single_observation_space.shape
                    assert info["TimeLimit.truncated"] is shielded  # a violation ends it
            return True

    from stable_baselines3.common.callbacks import ConvertCallback

    model = PPO("MlpPolicy", ours, n_steps=256, batch_size=256, n_epochs=1, seed=0, device="cpu")
    model.learn(2048, callback=ConvertCallback(Ends()))
    assert model.num_timesteps >= 2048
    counts = np.array(dones).sum(axis=1)
    assert np.any((counts > 0) & (counts < 4))  # some sub-envs ended while others ran on
    assert counts.sum() >= 8


def test_seeding_is_per_env_and_used_once() -> None:
    ours = SB3VecEnv(
        gym.make_vec("SafeExo-v0", num_envs=N, vectorization_mode="vector_entry_point")
    )
    ours.seed(11)
    first = ours.reset()
    for i in range(N):
        single, _ = gym.make("SafeExo-v0").reset(seed=11 + i)
        np.testing.assert_array_equal(first[i], single)
    again = ours.reset()  # no new seed: the generators go on, episodes differ
    assert not np.array_equal(first, again)
    assert ours.get_attr("render_mode") == [None] * N
    assert ours.env_is_wrapped(VectorBarrierShield) == [False] * N
    with pytest.raises(AgentInputError, match=r"gymnasium\.vector\.VectorEnv"):
        SB3VecEnv(gym.make("SafeExo-v0"))


def test_split_infos_follows_gymnasium_masks() -> None:
    info = {
        "cost": np.array([0.0, 2.0]),
        "_cost": np.array([True, True]),
        "final_x": np.array([None, 5], dtype=object),
        "_final_x": np.array([False, True]),
        "shield": {"B_hat": np.array([-0.5, -0.1]), "active": np.array([False, True])},
    }
    parts = split_infos(info, 2)
    assert parts == [
        {"cost": 0.0, "shield": {"B_hat": -0.5, "active": False}},
        {"cost": 2.0, "final_x": 5, "shield": {"B_hat": -0.1, "active": True}},
    ]
    assert type(parts[1]["cost"]) is float and type(parts[1]["shield"]["active"]) is bool


def _reference_split(info: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """The plain rule, one env and one key at a time: what ``split_infos`` must give."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get("_" + key)
        envs = [i for i in range(n) if mask is None or bool(mask[i])]
        parts = _reference_split(value, n) if isinstance(value, dict) else None
        for i in envs:
            if parts is not None:
                out[i][key] = parts[i]
            elif isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype != object:
                out[i][key] = value[i].item()  # the Python scalar
            else:
                out[i][key] = value[i]
    return out


def _assert_identical(got: Any, want: Any) -> None:
    """Equal values of the same types, and dicts with their keys in the same order."""
    assert type(got) is type(want), (got, want)
    if isinstance(want, (list, tuple)):
        assert len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            _assert_identical(g, w)
    elif isinstance(want, dict):
        assert list(got) == list(want)
        for key in want:
            _assert_identical(got[key], want[key])
    elif isinstance(want, np.ndarray):
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
    elif isinstance(want, float) and want != want:
        assert got != got  # NaN
    else:
        assert got == want


_DTYPES = (np.float64, np.float32, np.int64, np.int32, np.bool_)


@st.composite
def _vector_infos(draw: st.DrawFn, n: int, depth: int = 0) -> dict[str, Any]:
    """A vector env's info: 1-D arrays of any dtype, rows of a 2-D array, object arrays and
    lists, nested dicts, and Gymnasium's ``_key`` masks on some keys."""
    keys = draw(st.lists(st.sampled_from("abcdefgh"), unique=True, max_size=6))
    info: dict[str, Any] = {}
    for key in keys:
        kind = draw(st.sampled_from(["1d", "1d", "2d", "object", "list"] + ["dict"] * (depth < 2)))
        seed = draw(st.integers(0, 2**32 - 1))
        rng = np.random.default_rng(seed)
        if kind == "1d":
            dtype = draw(st.sampled_from(_DTYPES))
            value: Any = (rng.normal(size=n) * 10).astype(dtype)
            if dtype is np.float64 and draw(st.booleans()):
                value[rng.integers(n)] = np.nan
        elif kind == "2d":
            value = rng.normal(size=(n, 2))
        elif kind == "object":
            value = np.array([None, "s", 3, (1, 2)] * n, dtype=object)[:n]
        elif kind == "list":
            value = [float(x) for x in rng.normal(size=n)]
        else:
            value = draw(_vector_infos(n, depth + 1))
        info[key] = value
        if draw(st.booleans()):
            info["_" + key] = rng.random(n) < 0.5
    return info


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 6).flatmap(lambda n: st.tuples(st.just(n), _vector_infos(n))))
def test_split_infos_equals_the_plain_rule_on_random_nested_infos(case) -> None:
    n, info = case
    _assert_identical(split_infos(info, n), _reference_split(info, n))


def test_split_infos_refuses_a_value_with_too_few_entries() -> None:
    with pytest.raises(IndexError, match=r"info\['y'\] has 2 entries for 3 sub-envs"):
        split_infos({"y": np.zeros(2)}, 3)
    with pytest.raises(IndexError):
        split_infos({"y": np.zeros(2), "_y": np.ones(3, dtype=bool)}, 3)
    # extra entries beyond num_envs are ignored, as before
    assert split_infos({"y": np.arange(4.0)}, 3) == [{"y": 0.0}, {"y": 1.0}, {"y": 2.0}]


def test_set_options_refuses_different_dicts_at_the_call_and_keeps_the_previous() -> None:
    ours = SB3VecEnv(
        gym.make_vec("SafeExo-v0", num_envs=2, vectorization_mode="vector_entry_point")
    )
    ours.set_options({"kh": 5.0})
    with pytest.raises(AgentInputError, match="different"):
        ours.set_options([{"kh": 5.0}, {"kh": 6.0}])
    ours.reset()  # the options set before are used, nothing left behind
    assert [info["privileged"]["kh"] for info in ours.reset_infos] == [5.0, 5.0]
    ours.set_options([{"kh": 7.0}, {"kh": 7.0}])  # equal dicts are one dict
    ours.reset()
    assert [info["privileged"]["kh"] for info in ours.reset_infos] == [7.0, 7.0]
    ours.reset()  # options are used once
    assert [info["privileged"]["kh"] for info in ours.reset_infos] != [7.0, 7.0]


def test_per_index_calls_on_a_shared_batch_act_or_refuse_without_side_effects() -> None:
    venv = gym.make_vec(
        "SafeExo-v0", num_envs=3, vectorization_mode="vector_entry_point", render_mode="rgb_array"
    )
    ours = SB3VecEnv(venv)
    ours.seed(2)
    ours.reset()
    frames = venv.render()
    picked = ours.env_method("render", indices=[1])
    assert len(picked) == 1
    np.testing.assert_array_equal(picked[0], frames[1])
    with pytest.raises(AgentInputError, match=r"sub-envs \[1\] alone"):
        ours.set_attr("dt", 0.5, indices=1)
    assert venv.dt == 0.02  # nothing was set
    with pytest.raises(AgentInputError, match=r"sub-envs \[0, 2\] alone"):
        ours.env_method("shield_interface", indices=[0, 2])
    assert [c.dt for c in ours.env_method("shield_interface")] == [0.02] * 3
    ours.set_attr("marker", 1)
    assert ours.get_attr("marker", indices=[2]) == [1]


def test_per_index_calls_on_sub_env_objects_act_on_those_sub_envs() -> None:
    venv = SyncVectorEnv([_single(False) for _ in range(3)])
    ours = SB3VecEnv(venv)
    ours.set_attr("marker", "b", indices=1)
    assert [getattr(e, "marker", None) for e in venv.envs] == [None, "b", None]
    ours.reset()
    ours.set_attr("marker", "c", indices=[0, 2])
    assert ours.env_method("get_wrapper_attr", "marker", indices=[2, 1]) == ["c", "b"]


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 9), seed=st.integers(0, 2**32 - 1), extra=st.booleans())
def test_a_shield_report_splits_into_the_dicts_read_entry_by_entry(
    n: int, seed: int, extra: bool
) -> None:
    """The vector shield's info["shield"] takes the schema's own split (shields.report.
    info_dict); the dicts are those read entry by entry with .item(), and a dict that is not
    such a report (an extra key) is split generically, alike."""
    rng = np.random.default_rng(seed)
    kinds = (bool, float, np.int64)
    report = {k: rng.normal(size=n).astype(kinds[i % 3]) for i, k in enumerate(INFO_KEYS)}
    if extra:
        report["extra"] = rng.normal(size=n)
    expected = [{k: v[i].item() for k, v in report.items()} for i in range(n)]
    got = split_infos({"shield": report, "_shield": np.ones(n, bool)}, n)
    assert [part["shield"] for part in got] == expected
    for part in got:
        for k, v in part["shield"].items():
            assert type(v) is type(report[k][0].item())
