"""SafeExo-v0 physics and constraint accounting against an independent ODE oracle.

The oracle integrates ``me ÿ + be ẏ + kh y = kh u`` in physical coordinates ``(y, ẏ)`` with
``scipy.integrate.solve_ivp`` (no matrix exponential, no canonical form) and samples each
step on a fine grid to find the true between-sample peaks.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import safe_exo_env  # noqa: F401
from safe_exo_env.dynamics import expm_batched
from safe_exo_env.env import SafeExoEnv

DT = 0.02
ME, BE = 1.0, 12.0


def _rhs(kh: float, u: float, me: float = ME, be: float = BE):
    return lambda t, q: [q[1], (kh * (u - q[0]) - be * q[1]) / me]


def integrate(q0, kh, u, t1, *, me=ME, be=BE, fine: int = 0):
    """Physical state ``(y, ẏ)`` after ``t1`` s at constant ``u`` (``t1 < 0``: backwards)."""
    sol = solve_ivp(
        _rhs(kh, u, me, be),
        (0.0, t1),
        list(q0),
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
        dense_output=bool(fine),
    )
    if not fine:
        return sol.y[:, -1]
    return sol.y[:, -1], sol.sol(np.linspace(0.0, t1, fine + 1))


def to_canonical(q, me=ME, be=BE) -> np.ndarray:
    return np.array([q[0], q[1] + be / me * q[0]])


def to_physical(x, me=ME, be=BE) -> np.ndarray:
    return np.array([x[0], x[1] - be / me * x[0]])


def oracle_run(kh, x0, actions, *, u_max=1.2, fine=400):
    """Per step: canonical end state, fine-grid max |y| and max |ẏ| over ``[t_k, t_k+1]``."""
    q = to_physical(x0)
    ends, peaks = [], []
    for a in actions:
        u = u_max * float(np.clip(a, -1.0, 1.0))
        q, grid = integrate(q, kh, u, DT, fine=fine)
        ends.append(to_canonical(q))
        peaks.append((np.abs(grid[0]).max(), np.abs(grid[1]).max()))
    return np.array(ends), np.array(peaks)


def make(**kw) -> gym.Env:
    return gym.make("SafeExo-v0", **kw)


# -- dynamics --------------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(
    kh=st.floats(4.0, 12.0),
    me=st.floats(0.5, 2.0),
    be=st.floats(2.0, 15.0),
    x0=st.tuples(st.floats(-1.0, 1.0), st.floats(-5.0, 5.0)),
    actions=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=6),
)
def test_step_matches_solve_ivp(kh, me, be, x0, actions) -> None:
    env = SafeExoEnv(me=me, be=be, kh_range=(4.0, 12.0))
    _, info = env.reset(seed=0, options={"kh": kh, "state": x0})
    q = to_physical(np.array(x0), me, be)
    for a in actions:
        obs, _, _, _, info = env.step(np.array([a], dtype=np.float32))
        u = 1.2 * float(np.float32(a))
        q = integrate(q, kh, u, DT, me=me, be=be)
        np.testing.assert_allclose(info["privileged"]["x"], to_canonical(q, me, be), atol=1e-8)
        assert info["y"] == pytest.approx(q[0], abs=1e-8)
        assert obs[0] == pytest.approx(q[0], abs=1e-6)  # y / y_max with y_max = 1, float32
        assert obs[1] == np.float32(a)


@settings(max_examples=40, deadline=None)
@given(
    scale=st.sampled_from([1e-3, 0.1, 0.5, 2.0, 8.0]),
    seed=st.integers(0, 2**31 - 1),
)
def test_expm_batched_matches_scipy(scale, seed) -> None:
    X = np.random.default_rng(seed).normal(size=(6, 3, 3)) * scale
    ref = np.stack([expm(x) for x in X])
    # Norm-wise: squaring (large norms) amplifies rounding in both implementations.
    tol = 1e-13 if scale <= 0.5 else (1e-11 if scale <= 2.0 else 1e-10)
    for E, R in zip(expm_batched(X), ref, strict=True):
        assert np.abs(E - R).max() <= tol * np.abs(R).max()


@pytest.mark.parametrize("dt", [0.001, 0.02, 0.1, 1.0])
def test_zoh_maps_match_scipy_expm_of_the_augmented_matrix(dt: float) -> None:
    env = SafeExoEnv(dt=dt, preview=(dt,))
    for kh in (4.0, 7.5, 12.0):
        env.reset(seed=0, options={"kh": kh})
        aug = np.array([[-12.0, 1.0, 0.0], [-kh, 0.0, kh], [0.0, 0.0, 0.0]])
        np.testing.assert_allclose(
            env._state.phi, expm(aug * dt)[:2].ravel(), rtol=1e-12, atol=1e-15
        )


def test_default_substeps_resolve_peaks_to_1e_4() -> None:
    """The documented resolution: sub-sample spacing makes the interpolation error <= 1e-4."""
    env = make().unwrapped
    m = env.cfg.substeps
    assert m == 10
    # Worst |ÿ| and |y⃛| over the constraint box, from the ODE itself (kh at its maximum).
    ydd = 12.0 * (1.2 + 1.0) + 12.0 * 12.0
    yddd = 12.0 * 12.0 + 12.0 * ydd
    delta = env.dt / m
    assert delta**2 / 8 * ydd <= 1e-4
    assert delta**2 / 8 * yddd / 12.0 <= 1e-4
    # ... and one fewer sub-sample would not do.
    wider = env.dt / (m - 1)
    assert max(wider**2 / 8 * ydd, wider**2 / 8 * yddd / 12.0) > 1e-4


# -- between-sample violations --------------------------------------------------------------
def _state_before_peak(peak_q, kh, u, tau):
    """The state ``tau`` seconds before the trajectory passes through ``peak_q``."""
    return to_canonical(integrate(peak_q, kh, u, -tau))


@settings(max_examples=25, deadline=None)
@given(
    frac=st.floats(0.35, 0.65),
    overshoot=st.floats(1.5e-4, 3e-4),
    kh=st.floats(10.0, 12.0),
    sign=st.sampled_from([1.0, -1.0]),
)
def test_force_peak_strictly_between_control_samples_is_caught(frac, overshoot, kh, sign):
    # At the peak ẏ = 0 and y = ±(1 + overshoot); u = ∓ū pulls it back within the step.
    u = -sign * 1.2
    x0 = _state_before_peak([sign * (1.0 + overshoot), 0.0], kh, u, frac * DT)
    _, peaks = oracle_run(kh, x0, [u / 1.2])
    end = oracle_run(kh, x0, [u / 1.2])[0][0]
    assert abs(x0[0]) < 1.0 and abs(end[0]) < 1.0  # both control samples are inside
    assert peaks[0, 0] > 1.0 + 0.9 * overshoot  # ... the true trajectory is not
    env = make()
    env.reset(seed=0, options={"kh": kh, "state": x0})
    _, _, _, _, info = env.step(np.array([u / 1.2], dtype=np.float32))
    assert info["violations"]["force"] and info["cost"] >= 1.0
    assert abs(info["y"]) < 1.0


@settings(max_examples=25, deadline=None)
@given(
    frac=st.floats(0.4, 0.6),
    overshoot=st.floats(2e-3, 3e-3),
    kh=st.floats(10.0, 12.0),
    sign=st.sampled_from([1.0, -1.0]),
)
def test_force_rate_peak_strictly_between_control_samples_is_caught(frac, overshoot, kh, sign):
    # At a peak of ẏ, ÿ = 0: kh (u - y) = be ẏ fixes y for the chosen ẏ and u.
    # There y⃛ = -kh ẏ / me, so τ away from the peak |ẏ| has fallen by about kh·12·τ²/2: at
    # least 10·12·(0.4·DT)²/2 = 3.8e-3 > 3e-3 at the nearer control sample (frac in [0.4, 0.6];
    # with frac down to 0.35 some draws left an end at 12.00001, above the limit).
    u = sign * 1.2
    ydot = sign * (12.0 + overshoot)
    x0 = _state_before_peak([u - BE * ydot / kh, ydot], kh, u, frac * DT)
    ends, peaks = oracle_run(kh, x0, [u / 1.2])
    assert abs(to_physical(x0)[1]) < 12.0 and abs(to_physical(ends[0])[1]) < 12.0
    assert peaks[0, 1] > 12.0 + 0.9 * overshoot
    env = make()
    env.reset(seed=0, options={"kh": kh, "state": x0})
    _, _, _, _, info = env.step(np.array([u / 1.2], dtype=np.float32))
    assert info["violations"]["force_rate"]


@settings(max_examples=30, deadline=None)
@given(frac=st.floats(0.05, 1.0), kh=st.floats(4.0, 12.0), sign=st.sampled_from([1.0, -1.0]))
def test_any_peak_overshooting_by_1e_4_is_caught_wherever_it_falls(frac, kh, sign) -> None:
    u = -sign * 1.2
    x0 = _state_before_peak([sign * (1.0 + 1e-4), 0.0], kh, u, frac * DT)
    env = make()
    env.reset(seed=0, options={"kh": kh, "state": x0})
    _, _, _, _, info = env.step(np.array([u / 1.2], dtype=np.float32))
    assert info["violations"]["force"]


# -- cost accounting ----------------------------------------------------------------------
def _scripted_actions() -> np.ndarray:
    t = np.arange(600) * DT
    a = np.where(t < 4.0, 1.0, -1.0)  # push past +1, then pull past -1
    a[(t >= 8.0) & (t < 8.4)] = 1.4  # saturated: actuator violations on top
    a[(t >= 8.4) & (t < 10.0)] = np.sin(2 * np.pi * 2.0 * t[(t >= 8.4) & (t < 10.0)])
    return a.astype(np.float32)


def test_cost_accounting_matches_a_hand_count_on_a_scripted_trajectory() -> None:
    actions = _scripted_actions()
    kh = 12.0
    _, peaks = oracle_run(kh, np.zeros(2), actions, fine=200)
    # The hand count, step by step, from the fine oracle and the requested actions.
    force = peaks[:, 0] > 1.0
    rate = peaks[:, 1] > 12.0
    actuator = np.abs(actions) > 1.0
    expected = force.astype(float) + rate + actuator
    # No step may sit within the sub-sample resolution of a limit (the count would be moot).
    assert np.all(np.abs(peaks[:, 0] - 1.0) > 1e-4)
    assert force.sum() > 20 and actuator.sum() > 10 and 0 < expected.sum() < len(actions)

    env = make()
    env.reset(seed=0, options={"kh": kh})
    got, infos = [], []
    for a in actions:
        *_, info = env.step(np.array([a]))
        got.append(info["cost"])
        infos.append(info)
    np.testing.assert_array_equal(got, expected)
    assert [i["violations"]["force"] for i in infos] == force.tolist()
    assert [i["violations"]["actuator"] for i in infos] == actuator.tolist()
    assert infos[-1]["episode_cost"] == expected.sum()
    assert infos[-1]["episode_violating_steps"] == int((expected > 0).sum())


def test_paper_reference_fed_open_loop_breaks_the_force_limit() -> None:
    """u = 1.2 sin(0.05·2π t) held per step (the paper's unsafe reference, open loop)."""
    steps = 1000
    t = np.arange(steps) * DT
    actions = np.sin(0.05 * 2 * np.pi * t)
    for kh in (8.0, 12.0):  # 8 is the paper's true stiffness
        env = make(reference="paper")
        env.reset(seed=0, options={"kh": kh})
        ys, costs, refs = [], [], []
        for a in actions:
            *_, info = env.step(np.array([a]))
            ys.append(info["y"])
            costs.append(info["cost"])
            refs.append(info["ref"])
        # The oracle agrees, and the limit is broken by several percent.
        ends, _ = oracle_run(kh, np.zeros(2), actions, fine=2)
        np.testing.assert_allclose(ys, ends[:, 0], atol=1e-8)
        assert max(np.abs(ys)) > 1.05
        assert sum(costs) > 0 and info["episode_violating_steps"] > 50
        np.testing.assert_allclose(refs, 1.2 * np.sin(0.05 * 2 * np.pi * (t + DT)), atol=1e-12)


# -- observation carries no state -----------------------------------------------------------
@settings(max_examples=20, deadline=None)
@given(
    y0=st.floats(-1.0, 1.0),
    x2s=st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)),
    khs=st.tuples(st.floats(4.0, 12.0), st.floats(4.0, 12.0)),
    history=st.integers(0, 3),
)
def test_same_measurements_different_state_give_the_same_observation(y0, x2s, khs, history):
    obs = []
    for x2, kh in zip(x2s, khs, strict=True):
        env = make(history=history)
        o, _ = env.reset(seed=3, options={"kh": kh, "state": [y0, x2]})
        obs.append(o)
    np.testing.assert_array_equal(obs[0], obs[1])


@pytest.mark.parametrize("c", [0.5, -0.25])
def test_equilibria_of_different_stiffnesses_are_indistinguishable(c: float) -> None:
    """At y = u = c (ẏ = 0) every kh gives the same measurements, hence the same observations."""
    runs = []
    for kh in (4.0, 12.0):
        env = make(history=2)
        o, _ = env.reset(seed=1, options={"kh": kh, "state": [c, BE / ME * c]})
        seq = [o]
        for _ in range(200):
            o, *_, info = env.step(np.array([c / 1.2]))
            seq.append(o)
        runs.append((np.array(seq), info["privileged"]["kh"]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] != runs[1][1]


def test_observation_is_the_documented_function_of_measurements() -> None:
    """obs_k = [y_k, a_k, ref(t_k + {0, .2, .5, 1}), y_{k-1}, y_{k-2}, a_{k-1}, a_{k-2}].

    ``a_k`` is the action of step ``k`` (the one that produced ``y_k``), zeros before the start.
    """
    env = make(reference="paper", history=2)
    obs, info = env.reset(seed=0, options={"kh": 6.0})
    rng = np.random.default_rng(0)
    ys, acts = [info["y"]], [0.0]
    ref = lambda t: 1.2 * np.sin(0.05 * 2 * np.pi * t)  # noqa: E731
    for k in range(1, 120):
        a = float(rng.uniform(-1, 1))
        obs, *_, info = env.step(np.array([a], dtype=np.float32))
        ys.append(info["y"])
        acts.append(float(np.float32(a)))
        hist = lambda seq, j, k=k: seq[k - j] if k - j >= 0 else 0.0  # noqa: E731
        t = k * DT
        expected = [
            ys[k],
            acts[k],
            *ref(t + np.array([0.0, 0.2, 0.5, 1.0])),
            hist(ys, 1),
            hist(ys, 2),
            hist(acts, 1),
            hist(acts, 2),
        ]
        np.testing.assert_allclose(obs, np.array(expected, dtype=np.float32), rtol=0, atol=1e-7)


def test_no_observation_entry_tracks_the_hidden_state_or_stiffness() -> None:
    rows, x2, kh = [], [], []
    for seed in range(12):
        env = make(history=2)
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(150):
            obs, *_, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
            rows.append(obs)
            x2.append(info["privileged"]["x"][1])
            kh.append(info["privileged"]["kh"])
    O = np.array(rows, dtype=float)
    for target in (np.array(x2), np.array(kh)):
        for j in range(O.shape[1]):
            col = O[:, j]
            scale = (col @ target) / (target @ target)  # best fit col ≈ scale · target
            resid = np.linalg.norm(col - scale * target) / max(np.linalg.norm(col), 1e-12)
            assert resid > 0.05, f"obs[{j}] follows a hidden quantity"
    assert len(set(np.round(kh, 9))) == 12  # the stiffness did change between episodes


def test_initial_state_outside_is_not_reported_as_a_step_cost_until_stepped() -> None:
    env = make()
    _, info = env.reset(seed=0, options={"kh": 8.0, "state": [1.5, 18.0]})
    assert info["cost"] == 0.0 and info["privileged"]["x"].tolist() == [1.5, 18.0]
    _, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
    assert info["violations"]["force"] and math.isclose(info["episode_cost"], info["cost"])
