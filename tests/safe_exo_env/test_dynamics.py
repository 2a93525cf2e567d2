"""The plant's step functions: the cheap settling of a step equals the full sub-sample check."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from safe_exo_env import dynamics
from safe_exo_env.config import ExoConfig

CFG = ExoConfig()


@settings(max_examples=200, deadline=None)
@given(
    kh=st.floats(4.0, 12.0),
    y=st.floats(-1.2, 1.2),
    ydot=st.floats(-14.0, 14.0),
    a=st.floats(-1.0, 1.0),
)
def test_violations_equal_the_full_sub_sample_check(kh, y, ydot, a) -> None:
    """Wherever the step starts (inside, at or beyond a limit), the flags are those of every
    sub-sample: the settling from the two ends never hides a violation."""
    phi, clear, rows = dynamics.zoh_maps(np.array([kh]), CFG)
    phi1, clear1, rows1 = tuple(phi[:, 0].tolist()), tuple(clear[:, 0].tolist()), rows[..., 0]
    x1, x2, u = y, ydot + CFG.be / CFG.me * y, CFG.u_max * a
    n1, n2 = dynamics.transition(phi1, x1, x2, u)
    # The start is measured as the previous step's end would have been.
    ya, yd = dynamics.magnitudes(x1, x2, CFG)
    start_near = ya >= clear1[0] or yd >= clear1[1]
    force, rate, _ = dynamics.violations(clear1, rows1, x1, x2, u, n1, n2, start_near, CFG)
    py, pd = dynamics.subsample_peaks(rows1, x1, x2, u)
    assert (force, rate) == (bool(py > 1.0), bool(pd > 1.0))
    assert type(force) is bool and type(rate) is bool


def test_clear_levels_sit_just_below_the_limits() -> None:
    _, clear, _ = dynamics.zoh_maps(np.array([4.0, 8.0, 12.0]), CFG)
    assert np.all(clear < np.array([[CFG.y_max], [CFG.ydot_max]]))
    # The curvature within one 20 ms step is small: the levels give away about 2 %, so only
    # steps that end within 2 % of a limit need their sub-samples.
    assert np.all(clear > 0.97 * np.array([[CFG.y_max], [CFG.ydot_max]]))


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 6))
def test_a_batch_is_flagged_as_its_envs_one_by_one(seed, n) -> None:
    """Arrays and floats: the same flags for each env, with the batch's lowest levels."""
    rng = np.random.default_rng(seed)
    kh = rng.uniform(4.0, 12.0, n)
    phi, clear, rows = dynamics.zoh_maps(kh, CFG)
    x1, ydot, a = rng.uniform(-1.1, 1.1, n), rng.uniform(-13.0, 13.0, n), rng.uniform(-1, 1, n)
    x2, u = ydot + CFG.be / CFG.me * x1, CFG.u_max * a
    n1, n2 = dynamics.transition(tuple(phi), x1, x2, u)
    low = (float(clear[0].min()), float(clear[1].min()))
    force, rate, _ = dynamics.violations(low, rows, x1, x2, u, n1, n2, True, CFG)
    for i in range(n):
        one = tuple(phi[:, i].tolist())
        m1, m2 = dynamics.transition(one, x1[i], x2[i], u[i])
        assert (m1, m2) == (n1[i], n2[i])
        f, r, _ = dynamics.violations(
            tuple(clear[:, i].tolist()), rows[..., i], x1[i], x2[i], u[i], m1, m2, True, CFG
        )
        assert (f, r) == (bool(force[i]), bool(rate[i]))
