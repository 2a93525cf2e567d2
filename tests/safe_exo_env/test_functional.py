"""``safe_exo_env.functional``: one step and one reset, the same on Python floats and on arrays.

The oracle for the batch is the same functions run on each env alone as Python floats: every
observation, reward, flag and info value must agree bit for bit, near the limits, with
saturated actions and with a stiffness schedule.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safe_exo_env import EnvConfigError
from safe_exo_env import functional as F
from safe_exo_env.config import ExoConfig


def _params(**kw) -> F.EnvParams:
    return F.EnvParams(ExoConfig(**kw), 25)


def _flat(info: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out.update(_flat(value, prefix + key + "."))
        else:
            out[prefix + key] = value
    return out


def _rngs(seeds: list[int]) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in seeds]


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(1, 4),
    seed=st.integers(0, 2**16),
    schedule=st.sampled_from([None, {"kind": "piecewise", "every": 3}]),
    history=st.integers(0, 2),
)
def test_batch_step_equals_each_env_on_floats(n, seed, schedule, history) -> None:
    params = _params(kh_schedule=schedule, history=history)
    rng = np.random.default_rng(seed)
    # starts anywhere in and around the limits, so the sub-sample check runs
    x0 = rng.uniform([-1.1, -3.0], [1.1, 3.0], (n, 2))
    kh = rng.uniform(4.0, 12.0, n)
    seeds = rng.integers(0, 2**31, n).tolist()
    batch = F.initial(_rngs(seeds), params, kh, x0, 30)
    ones = [
        F.initial(_rngs([s]), params, kh[i : i + 1], x0[i : i + 1], 30, one=True)
        for i, s in enumerate(seeds)
    ]
    info_b = _flat(F.reset_info(batch, params))
    for i, one in enumerate(ones):
        np.testing.assert_array_equal(batch.obs[i], one.obs)
        for key, value in _flat(F.reset_info(one, params)).items():
            np.testing.assert_array_equal(info_b[key][i], value, err_msg=key)
    for t in range(40):
        a = rng.uniform(-1.5, 1.5, n)  # some saturate: an actuator violation
        batch, r, term, trunc, info = F.step(batch, a, params)
        info_b = _flat(info)
        for i in range(n):
            ones[i], r1, term1, trunc1, info1 = F.step(ones[i], float(a[i]), params)
            assert type(r1) is float and type(term1) is bool and type(trunc1) is bool
            np.testing.assert_array_equal(batch.obs[i], ones[i].obs, err_msg=f"obs {t}")
            assert (r[i], term[i], trunc[i]) == (r1, term1, trunc1), t
            for key, value in _flat(info1).items():
                np.testing.assert_array_equal(info_b[key][i], value, err_msg=f"{key} {t}")


def test_restart_replaces_only_the_given_envs_and_writes_no_handed_out_array() -> None:
    params = _params()
    state = F.initial(_rngs([1, 2, 3]), params, width=30)
    for _ in range(5):
        state, _, _, _, info = F.step(state, np.array([0.9, -0.9, 0.3]), params)
    before = {k: np.array(v, copy=True) for k, v in _flat(info).items()}
    fresh = F.initial(_rngs([9]), params, np.array([7.0]), np.array([[0.2, 0.1]]), 30)
    new = F.restart(state, np.array([1]), fresh)
    for key, value in _flat(info).items():  # the info handed out before is unchanged
        np.testing.assert_array_equal(value, before[key], err_msg=key)
    assert (new.x1[1], new.x2[1], new.kh[1], new.steps[1]) == (0.2, 0.1, 7.0, 0)
    np.testing.assert_array_equal(new.obs[1], fresh.obs[0])
    for field in ("x1", "x2", "u", "steps", "episode_cost", "kh", "ref"):
        mine, theirs = getattr(new, field), getattr(state, field)
        np.testing.assert_array_equal(mine[[0, 2]], theirs[[0, 2]], err_msg=field)
    assert new.near and not new.synced


def test_unknown_keyword_is_refused_with_the_valid_ones_listed() -> None:
    with pytest.raises(EnvConfigError, match=r"\['stiffness'\].*'kh_range'.*'kh_schedule'"):
        ExoConfig.from_kwargs({"stiffness": 3.0})


@pytest.mark.parametrize("limit", [0, -1, 2.5, "10"])
def test_bad_limit_is_refused(limit) -> None:
    with pytest.raises(EnvConfigError, match="max_episode_steps"):
        F.EnvParams(ExoConfig(), limit)
