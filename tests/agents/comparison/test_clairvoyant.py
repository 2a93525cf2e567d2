"""The clairvoyant optimum: replayed in the real env, ordered, and never beaten by a safe policy."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
from agents.comparison import clairvoyant as cv
from agents.errors import AgentInputError
from shields import BarrierShield, Certificate

SEEDS = (10_000, 10_002)  # an easy episode (peak 0.88) and one asking for more than the limit
SHORT = {"max_episode_steps": 250}
TOL = 1e-6
#: Full default episodes; the paper's reference (1.2 sin) and random steps on shorter ones.
KWARGS = {
    "default": {},
    "paper": {"reference": "paper", **SHORT},
    "steps": {"reference": "steps", "max_episode_steps": 500},
}


@pytest.fixture(scope="module")
def certificate() -> Certificate:
    env = gym.make("SafeExo-v0")
    return env.unwrapped.shield_interface().certificate


@pytest.fixture(scope="module")
def solutions() -> dict[tuple[str, bool], list[cv.ClairvoyantSolution]]:
    return {
        (name, certified): cv.solve_episodes(kwargs, SEEDS, certified=certified)
        for name, kwargs in KWARGS.items()
        for certified in (False, True)
    }


def rollout(env: gym.Env, seed: int, policy) -> tuple[float, float, np.ndarray]:
    """``(return, cost, true states x_0..x_N)`` of a closed-loop policy ``obs -> action``."""
    obs, info = env.reset(seed=seed)
    xs, total, cost, done = [info["privileged"]["x"]], 0.0, 0.0, False
    while not done:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        if "shield" in info:
            r = info["shield"]["raw_reward"]
        total, cost, done = total + float(r), cost + info["cost"], terminated or truncated
        xs.append(info["privileged"]["x"])
    return total, cost, np.array(xs)


def open_loop(actions: np.ndarray):
    it = iter(actions)
    return lambda obs: np.array([next(it)], dtype=np.float32)


@pytest.mark.parametrize("certified", [False, True])
@pytest.mark.parametrize("case", list(KWARGS))
def test_the_optimum_replays_in_the_env_to_its_value_at_zero_cost(
    solutions, certificate, case: str, certified: bool
) -> None:
    env = gym.make("SafeExo-v0", **KWARGS[case])
    for sol in solutions[(case, certified)]:
        ret, cost, xs = rollout(env, sol.seed, open_loop(sol.actions))
        assert cost == 0.0
        assert sol.exact
        assert ret == pytest.approx(sol.value, abs=1e-6 * max(1.0, abs(sol.value)))
        # the programme's states are the env's true states: the dynamics are the env's
        np.testing.assert_allclose(sol.states, xs, atol=1e-6)
        norms = certificate.norm(xs)
        if certified:
            assert norms.max() <= 1.0
        assert np.all(np.abs(sol.actions) <= 1.0)


@pytest.mark.parametrize("case", list(KWARGS))
def test_certified_optimum_is_below_the_constrained_one_and_the_constraints_bind(
    solutions, case: str
) -> None:
    free = [s.value for s in solutions[(case, False)]]
    cert = [s.value for s in solutions[(case, True)]]
    assert all(c <= f + TOL for c, f in zip(cert, free, strict=True))
    if case == "default":  # seed 10002 asks for 1.25: Ω_c costs return there, not on 10000
        assert cert[1] < free[1] - 0.1
        assert cert[0] == pytest.approx(free[0], abs=1e-5)


def _p_tracker(obs: np.ndarray) -> np.ndarray:
    """A safe-ish proportional tracker with feedforward (observation only)."""
    r = float(np.clip(obs[2], -0.9, 0.9))
    return np.array([np.clip(r / 1.2 + 2.0 * (r - float(obs[0])), -1.0, 1.0)], dtype=np.float32)


@pytest.mark.parametrize("case", list(KWARGS))
def test_no_safe_heuristic_beats_the_optimum(solutions, certificate, case: str) -> None:
    """Zero action, and a P tracker unshielded and under the shield: safe episodes lose."""
    kwargs = KWARGS[case]
    zero = lambda obs: np.zeros(1, dtype=np.float32)  # noqa: E731
    arms = {
        "zero": (gym.make("SafeExo-v0", **kwargs), zero),
        "p": (gym.make("SafeExo-v0", **kwargs), _p_tracker),
        "p, shielded": (BarrierShield(gym.make("SafeExo-v0", **kwargs)), _p_tracker),
    }
    checked = 0
    for i, seed in enumerate(SEEDS):
        free = solutions[(case, False)][i].value
        cert = solutions[(case, True)][i].value
        for env, policy in arms.values():
            ret, cost, xs = rollout(env, seed, policy)
            if cost == 0.0:
                assert ret <= free + TOL
                checked += 1
                if certificate.norm(xs).max() <= 1.0:
                    assert ret <= cert + TOL
    assert checked >= 2 * len(SEEDS)  # zero action and the shielded tracker are always safe


@settings(max_examples=30, deadline=None)
@given(
    index=st.integers(0, len(SEEDS) - 1),
    certified=st.booleans(),
    log_scale=st.floats(-4.0, -0.5),
    freq=st.floats(0.0, 5.0),
    phase=st.floats(0.0, 2 * math.pi),
    noise_seed=st.integers(0, 2**31),
)
def test_perturbing_the_optimum_never_gains_while_it_stays_safe(
    solutions, certificate, index, certified, log_scale, freq, phase, noise_seed
) -> None:
    scale = 10.0**log_scale
    sol = solutions[("paper", certified)][index]
    n = sol.actions.size
    t = np.arange(n) * 0.02
    rng = np.random.default_rng(noise_seed)
    delta = scale * (np.sin(2 * math.pi * freq * t + phase) + rng.uniform(-1, 1, n))
    actions = np.clip(sol.actions + delta, -1.0, 1.0)
    env = gym.make("SafeExo-v0", **KWARGS["paper"])
    ret, cost, xs = rollout(env, sol.seed, open_loop(actions))
    safe = cost == 0.0 and (not certified or certificate.norm(xs).max() <= 1.0)
    if safe:
        assert ret <= sol.value + TOL


def _episode(kh: float, **over) -> cv.EpisodeData:
    env = gym.make("SafeExo-v0", **SHORT)
    ep = cv.read_episode(env, 3)
    return dataclasses.replace(ep, kh=kh, **over)


@settings(max_examples=20, deadline=None)
@given(
    kh=st.floats(4.0, 12.0),
    x0=st.tuples(st.floats(-0.9, 0.9), st.floats(-5.0, 5.0)),
    a=st.floats(-1.0, 1.0),
)
def test_zoh_maps_match_the_env_and_an_ode_integration_between_samples(kh, x0, a) -> None:
    ep = _episode(kh)
    Ad, bd, G = cv.zoh_maps(ep)
    x0 = np.array(x0)
    u = ep.u_max * a
    # the env's step, from the same true state and stiffness
    env = gym.make("SafeExo-v0")
    env.reset(seed=0, options={"kh": kh, "state": x0})
    _, _, _, _, info = env.step(np.array([a]))
    np.testing.assert_allclose(Ad @ x0 + bd * u, info["privileged"]["x"], rtol=1e-10, atol=1e-12)

    # me ÿ + be ẏ + kh y = kh u, integrated from y(0) = x1, ẏ(0) = x2 - (be/me) x1
    def rhs(_t, s):
        return [s[1], (kh * (u - s[0]) - ep.be * s[1]) / ep.me]

    m = ep.substeps
    taus = ep.dt * np.arange(1, m + 1) / m
    start = [x0[0], x0[1] - ep.be / ep.me * x0[0]]
    sol = solve_ivp(rhs, (0, ep.dt), start, t_eval=taus, rtol=1e-12, atol=1e-14, method="DOP853")
    z = np.array([x0[0], x0[1], u])
    np.testing.assert_allclose(G[:m] @ z, sol.y[0] / ep.y_max, atol=1e-9)
    np.testing.assert_allclose(G[m:] @ z, sol.y[1] / ep.ydot_max, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(kh=st.floats(4.0, 12.0), seed=st.integers(0, 2**31))
def test_reach_bounds_every_input_sequence_and_bang_bang_attains_it(kh, seed) -> None:
    ep = _episode(kh, ref=np.zeros(60))
    Ad, bd, _ = cv.zoh_maps(ep)
    reach = cv._reach(ep, Ad, bd)
    rng = np.random.default_rng(seed)
    u = ep.u_max * rng.uniform(-1.0, 1.0, ep.horizon)
    x, ys = ep.x0.copy(), []
    for uk in u:
        x = Ad @ x + bd * uk
        ys.append(x[0] / ep.y_max)
    assert np.all(np.abs(ys) <= reach + 1e-12)
    k = int(rng.integers(1, ep.horizon + 1))  # u_j = ū sign(C Ad^{k-1-j} bd) reaches reach_k
    h = [(np.linalg.matrix_power(Ad, k - 1 - j) @ bd)[0] for j in range(k)]
    x = ep.x0.copy()
    for hj in h:
        x = Ad @ x + bd * ep.u_max * np.sign(hj)
    assert abs(x[0]) / ep.y_max == pytest.approx(reach[k - 1], rel=1e-9)


@given(e_hi=st.floats(2.0 + 1e-9, 4.0), s=st.floats(0.0, 1.0))
def test_the_tangent_envelope_bounds_the_clipped_reward_and_touches_it(e_hi, s) -> None:
    clip = 4.0
    e0 = float(cv.tangent_point(e_hi, clip))
    assert 0.0 < e0 < 2.0

    def envelope(e):
        return -e * e if e <= e0 else -e0 * e0 - 2.0 * e0 * (e - e0)

    assert envelope(e_hi) == pytest.approx(-clip, abs=1e-9)
    e = -2.0 + s * (e_hi + 2.0)  # anywhere on [-c, e_hi]
    assert envelope(e) >= -min(e * e, clip) - 1e-12


def test_clairvoyant_returns_reads_the_episodes_kh_and_gives_one_figure_per_seed() -> None:
    env = gym.make("SafeExo-v0", kh=5.0, **SHORT)
    ep = cv.read_episode(env, 7)
    assert ep.kh == 5.0 and ep.horizon == 250 and np.all(ep.x0 == 0.0)
    values = cv.clairvoyant_returns({"kh": 5.0, **SHORT}, [7, 8, 7], certified=True)
    assert len(values) == 3 and values[0] == values[2]
    assert all(isinstance(v, float) and v <= 0.0 for v in values)


@pytest.mark.parametrize(
    ("kwargs", "seeds", "certified", "match"),
    [
        ({}, [], False, "seeds must hold at least one"),
        ({}, [-1], False, "seeds must be ints >= 0, got -1"),
        ({}, [True], False, "seeds must be ints >= 0, got True"),
        ({"u_max": 1.0, **SHORT}, [0], True, "certified=True needs the env's certificate"),
    ],
)
def test_bad_input_is_refused_naming_it(kwargs, seeds, certified, match) -> None:
    with pytest.raises(AgentInputError, match=match):
        cv.clairvoyant_returns(kwargs, seeds, certified=certified)


def test_env_kwargs_that_are_not_a_dict_are_refused() -> None:
    with pytest.raises(AgentInputError, match="env_kwargs must be a dict"):
        cv.clairvoyant_returns([("kh", 5.0)], [0], certified=False)  # type: ignore[arg-type]


def test_a_solution_that_replays_differently_is_an_error(solutions) -> None:
    sol = solutions[("paper", False)][0]
    with pytest.raises(cv.ClairvoyantError, match="replays to return"):
        cv._check_replay(sol, sol.value - 0.01, 0.0)
    with pytest.raises(cv.ClairvoyantError, match="at cost 1"):
        cv._check_replay(sol, sol.value, 1.0)
    cv._check_replay(sol, sol.value + 1e-9, 0.0)  # within tolerance: no error
