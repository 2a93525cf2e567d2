"""The learner options of the shield: observing it, and the shaped reward (shields/learner.py)."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from shields import BarrierShield, ShieldConfigError, VectorBarrierShield
from shields.learner import SHIELD_FEATURES, append_features, check_features, shaped_reward
from shields.logic import Decision

ALL = ("B_hat", "mode", "filters")


@given(st.permutations(SHIELD_FEATURES), st.integers(0, 3))
def test_features_come_in_one_order_whatever_order_is_asked(names: list[str], k: int) -> None:
    chosen = names[:k]
    assert check_features(chosen) == tuple(n for n in SHIELD_FEATURES if n in chosen)


@pytest.mark.parametrize("bad", ["B_hat", ["b_hat"], ["mode", "mode"], ["B_hat", "x"]])
def test_a_typo_or_a_bare_string_is_refused_naming_the_choices(bad) -> None:
    with pytest.raises(ShieldConfigError, match="observe_shield"):
        BarrierShield(gym.make("SafeExo-v0"), observe_shield=bad)


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "1"])
@pytest.mark.parametrize("name", ["intervention_penalty", "correction_penalty"])
def test_a_penalty_that_is_not_a_finite_number_ge_0_is_refused(name: str, bad) -> None:
    with pytest.raises(ShieldConfigError, match=name):
        BarrierShield(gym.make("SafeExo-v0"), **{name: bad})


@settings(max_examples=30)
@given(st.integers(1, 5), st.integers(1, 4), st.sampled_from(range(1, 8)), st.randoms())
def test_one_env_and_a_batch_get_the_same_features(n: int, d: int, mask: int, rnd) -> None:
    names = tuple(f for i, f in enumerate(SHIELD_FEATURES) if mask >> i & 1)
    rng = np.random.default_rng(rnd.randint(0, 2**32 - 1))
    obs = rng.normal(size=(n, d)).astype(np.float32)
    b_hat, backup, theta = rng.normal(size=n), rng.random(n) < 0.5, rng.normal(size=(n, 4))
    batch = append_features(obs, names, b_hat, backup, theta)
    assert batch.dtype == np.float32
    for i in range(n):
        one = append_features(obs[i], names, float(b_hat[i]), bool(backup[i]), theta[i])
        np.testing.assert_array_equal(one, batch[i])
        np.testing.assert_array_equal(one[:d], obs[i])


def _unsafe(obs: np.ndarray) -> float:
    return float(np.clip(4.0 * (obs[2] - obs[0]) + obs[2], -1.0, 1.0))


def test_the_observed_features_are_the_shields_own() -> None:
    """Same seed, same actions: the prefix is the plain shield's observation, and the extra
    columns are the B̂ it reports, its mode for the next step and its filter state."""
    plain = BarrierShield(gym.make("SafeExo-v0", reference="paper"))
    seen = BarrierShield(gym.make("SafeExo-v0", reference="paper"), observe_shield=ALL)
    d = plain.observation_space.shape[0]
    n2 = seen.core.theta.shape[0]
    assert seen.observation_space.shape == (d + 2 + n2,)
    obs_p, _ = plain.reset(seed=3)
    obs_s, info = seen.reset(seed=3)
    modes = set()
    for _ in range(600):
        assert seen.observation_space.contains(obs_s)
        np.testing.assert_array_equal(obs_s[:d], obs_p)
        assert obs_s[d] == np.float32(info["shield"]["B_hat"])
        assert obs_s[d + 1] == float(seen.core.backup)
        np.testing.assert_array_equal(obs_s[d + 2 :], seen.core.theta.astype(np.float32))
        modes.add(bool(obs_s[d + 1]))
        action = np.array([_unsafe(obs_p)], np.float32)
        obs_p, *_ = plain.step(action)
        obs_s, *_, info = seen.step(action)
    assert modes == {False, True}  # the tracker drives the shield into backup and back


@pytest.mark.parametrize("autoreset", ["NextStep", "SameStep", "Disabled"])
def test_the_vector_shield_observes_each_env_as_a_single_shield_does(autoreset: str) -> None:
    """Every autoreset mode, across an episode end: the features of sub-env i equal those of a
    single shield on the same seed; at a same-step autoreset, the final observation carries
    the features at the episode's end, the returned one those of the new episode."""
    num, names = 2, ("B_hat", "mode")
    mode = gym.vector.AutoresetMode(autoreset)
    venv = VectorBarrierShield(
        gym.make_vec(
            "SafeExo-v0",
            num_envs=num,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": mode},
            reference="paper",
            max_episode_steps=120,
        ),
        observe_shield=names,
    )
    singles = [
        BarrierShield(
            gym.make("SafeExo-v0", reference="paper", max_episode_steps=120), observe_shield=names
        )
        for _ in range(num)
    ]
    assert venv.single_observation_space == singles[0].observation_space
    vobs, _ = venv.reset(seed=7)
    sobs = [e.reset(seed=7 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_allclose(vobs, np.stack(sobs), atol=1e-6)
    pending = np.zeros(num, dtype=bool)
    for t in range(300):
        actions = np.array([[_unsafe(o)] for o in vobs], np.float32)
        if mode is gym.vector.AutoresetMode.DISABLED and pending.any():
            vobs, _ = venv.reset(options={"reset_mask": pending})
            for i in np.flatnonzero(pending):
                sobs[i], _ = singles[i].reset()
            pending[:] = False
            np.testing.assert_allclose(vobs, np.stack(sobs), atol=1e-6)
            continue
        vobs, _, _, _, vinfo = venv.step(actions)
        for i, e in enumerate(singles):
            if sobs[i] is None:  # next-step autoreset: this step was the reset
                sobs[i], _ = e.reset()
            else:
                sobs[i], _, s_term, s_trunc, _ = e.step(actions[i])
                if s_term or s_trunc:
                    if mode is gym.vector.AutoresetMode.SAME_STEP:
                        final = vinfo["final_obs"][i]
                        np.testing.assert_allclose(final, sobs[i], atol=1e-6, err_msg=f"t={t}")
                        sobs[i], _ = e.reset()
                    elif mode is gym.vector.AutoresetMode.NEXT_STEP:
                        np.testing.assert_allclose(vobs[i], sobs[i], atol=1e-6)
                        sobs[i] = None
                        continue
                    else:
                        pending[i] = True
            np.testing.assert_allclose(vobs[i], sobs[i], atol=1e-6, err_msg=f"t={t} env={i}")


def _decision(proposed: float, applied: float, overridden: bool) -> Decision:
    valid = bool(np.isfinite(proposed))
    return Decision(proposed, valid, overridden, applied, applied, overridden)


@given(
    st.floats(0, 5),
    st.floats(0, 5),
    st.floats(-1, 1) | st.just(float("nan")),
    st.floats(-1, 1),
    st.floats(-4, 0),
)
def test_the_shaped_reward_charges_the_correction_not_just_the_override(
    c_o: float, c_a: float, proposed: float, applied: float, reward: float
) -> None:
    overridden = not (proposed == applied)
    shaped = shaped_reward(reward, _decision(proposed, applied, overridden), c_o, c_a, 2.0)
    correction = 2.0 if np.isnan(proposed) else abs(applied - proposed)
    assert shaped == pytest.approx(reward - c_o * overridden - c_a * correction)
    assert shaped <= reward


def test_the_vector_shield_charges_no_penalty_on_an_autoreset_step() -> None:
    venv = VectorBarrierShield(
        gym.make_vec("SafeExo-v0", num_envs=2, max_episode_steps=50, reference="paper"),
        intervention_penalty=0.5,
        correction_penalty=1.0,
    )
    venv.reset(seed=1)
    charged = 0
    for t in range(120):
        _, reward, _, _, info = venv.step(np.full((2, 1), np.nan, np.float32))  # always invalid
        s = info["shield"]
        counted = s["episode_steps"] > 0  # zero only at an autoreset step
        expected = s["raw_reward"] - np.where(counted, 0.5 + 1.0 * 2.0, 0.0)
        np.testing.assert_allclose(reward, expected, err_msg=f"t={t}")
        charged += int(counted.sum())
    assert 0 < charged < 240  # both kinds of step occurred


def test_with_no_option_nothing_changes() -> None:
    """The default wrapper hands the env's observation and reward through untouched."""
    env = gym.make("SafeExo-v0")
    shielded = BarrierShield(gym.make("SafeExo-v0"))
    assert shielded.observation_space == env.observation_space
    a, _ = env.reset(seed=2)
    b, _ = shielded.reset(seed=2)
    for action in itertools.islice(itertools.cycle([0.0, 0.3, -0.2]), 50):
        a, ra, *_ = env.step(np.array([action], np.float32))
        b, rb, *_ = shielded.step(np.array([action], np.float32))
        assert a is not None and np.array_equal(a, b) and ra == rb
