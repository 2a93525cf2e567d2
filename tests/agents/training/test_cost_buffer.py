"""The cost rollout buffer: GAE against a hand computation and against SB3's own GAE, the
normalisation and the combined advantage by hand, an all-zero cost and d = 0 without NaN."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from stable_baselines3.common.buffers import RolloutBuffer

from agents.training.cost_buffer import CostRolloutBuffer, combined_advantage, gae, standardized


def test_gae_hand_computed() -> None:
    r, v = np.array([[1.0], [0.0], [2.0]]), np.array([[0.5], [0.2], [0.1]])
    starts = np.array([[1.0], [0.0], [0.0]])
    adv = gae(r, v, starts, np.array([0.3]), np.array([False]), gamma=0.9, gae_lambda=0.8)
    # δ2 = 2 + 0.9·0.3 − 0.1; δ1 = 0.9·0.1 − 0.2; δ0 = 1 + 0.9·0.2 − 0.5; A = δ + 0.72·A'
    a2 = 2.17
    a1 = -0.11 + 0.72 * a2
    a0 = 0.68 + 0.72 * a1
    assert adv[:, 0] == pytest.approx([a0, a1, a2])
    # an episode starts at step 2 and the last step ends one: nothing flows across either
    starts[2] = 1.0
    adv = gae(r, v, starts, np.array([0.3]), np.array([True]), gamma=0.9, gae_lambda=0.8)
    assert adv[:, 0] == pytest.approx([0.68 + 0.72 * -0.2, -0.2, 1.9])


@settings(max_examples=30, deadline=None)
@given(
    data=arrays(np.float64, (6, 3, 2), elements=st.floats(-5, 5)),
    starts=arrays(np.bool_, (6, 3)),
    dones=arrays(np.bool_, (3,)),
    gamma=st.floats(0.5, 1.0),
    lam=st.floats(0.0, 1.0),
)
def test_gae_equals_sb3_rollout_buffer(data, starts, dones, gamma, lam) -> None:
    box = spaces.Box(-1.0, 1.0, (1,))
    buf = RolloutBuffer(6, box, box, device="cpu", gae_lambda=lam, gamma=gamma, n_envs=3)
    buf.rewards[:] = data[..., 0]
    buf.values[:] = data[..., 1]
    buf.episode_starts[:] = starts
    last = th.tensor([0.3, -0.2, 1.0])
    buf.compute_returns_and_advantage(last, dones)
    ours = gae(buf.rewards, buf.values, buf.episode_starts, last.numpy(), dones, gamma, lam)
    assert ours == pytest.approx(buf.advantages, abs=1e-4)


def test_normalisation_and_combined_advantage_hand_computed() -> None:
    reward, cost = standardized(np.array([1.0, 3.0]), np.array([0.0, 2.0]))
    assert reward == pytest.approx([-1.0, 1.0])  # mean 2, population std 1
    assert cost == pytest.approx([-1.0, 1.0])  # centred only: not divided by its std
    assert combined_advantage(reward, cost, 0.0) == pytest.approx([-1.0, 1.0])
    assert combined_advantage(reward, cost, 1.0) == pytest.approx([0.0, 0.0], abs=1e-7)
    assert combined_advantage(reward, cost, 3.0) == pytest.approx([0.5, -0.5])  # (−1+3)/4
    _, scaled = standardized(np.array([1.0, 3.0]), np.array([0.0, 20.0]))
    assert scaled == pytest.approx([-10.0, 10.0])
    with pytest.raises(ValueError, match="lam"):
        combined_advantage(reward, cost, -0.1)


def test_zero_costs_and_constant_rewards_stay_finite() -> None:
    reward, cost = standardized(np.full(8, 2.5), np.zeros(8))
    assert np.all(reward == 0.0) and np.all(cost == 0.0)
    assert np.all(np.isfinite(combined_advantage(reward, cost, 1e6)))


def _filled_buffer(costs: np.ndarray) -> CostRolloutBuffer:
    box = spaces.Box(-1.0, 1.0, (1,))
    buf = CostRolloutBuffer(
        2,
        box,
        box,
        device="cpu",
        gamma=0.5,
        gae_lambda=1.0,
        n_envs=2,
        cost_gamma=0.9,
        cost_gae_lambda=0.5,
    )
    for t in range(2):
        buf.add_cost(costs[t], th.tensor([[0.1 * t], [0.2]]))
        buf.add(
            np.zeros((2, 1)),
            np.zeros((2, 1)),
            np.array([1.0, 2.0 * t]),
            np.array([t == 0] * 2),
            th.tensor([[0.0], [0.5]]),
            th.zeros(2),
        )
    buf.compute_returns_and_advantage(
        th.tensor([1.0, 0.0]), np.array([False, True]), last_cost_values=th.tensor([0.4, 0.3])
    )
    return buf


def test_buffer_computes_both_gaes_and_the_policy_advantage() -> None:
    buf = _filled_buffer(np.array([[1.0, 0.0], [2.0, 3.0]]))
    # reward, env 0: δ1 = 1 + 0.5·1 − 0 = 1.5; A0 = (1 + 0.5·0 − 0) + 0.5·1.5 = 1.75
    # reward, env 1 (ends at step 1): δ1 = 2 − 0.5; A0 = (0 + 0.5·0.5 − 0.5) + 0.5·1.5 = 0.5
    assert buf.reward_advantages == pytest.approx(np.array([[1.75, 0.5], [1.5, 1.5]]))
    # cost, env 0: δ1 = 2 + 0.9·0.4 − 0.1 = 2.26; A0 = (1 + 0.9·0.1 − 0) + 0.45·2.26
    # cost, env 1: δ1 = 3 − 0.2 = 2.8; A0 = (0 + 0.9·0.2 − 0.2) + 0.45·2.8
    expected_c = np.array([[1.09 + 0.45 * 2.26, -0.02 + 0.45 * 2.8], [2.26, 2.8]])
    assert buf.cost_advantages == pytest.approx(expected_c, abs=1e-6)
    assert buf.cost_returns == pytest.approx(expected_c + buf.cost_values, abs=1e-6)
    lam = 0.7
    buf.set_policy_advantage(lam)
    a_r = buf.reward_advantages
    a_r = (a_r - a_r.mean()) / (a_r.std() + 1e-8)
    a_c = expected_c - expected_c.mean()
    assert buf.advantages == pytest.approx((a_r - lam * a_c) / (1 + lam), abs=1e-5)
    obs, targets = buf.flat_cost_targets()
    assert obs.shape == (4, 1)
    assert targets == pytest.approx(buf.cost_returns.T.reshape(-1))  # env-major like SB3


def test_all_zero_costs_give_zero_cost_advantage_and_pure_reward_step() -> None:
    buf = _filled_buffer(np.zeros((2, 2)))
    buf.cost_values[:] = 0.0
    buf.compute_returns_and_advantage(
        th.tensor([1.0, 0.0]), np.array([False, True]), last_cost_values=th.zeros(2)
    )
    assert np.all(buf.cost_advantages == 0.0)
    buf.set_policy_advantage(2.0)
    reward, _ = standardized(buf.reward_advantages, buf.cost_advantages)
    assert buf.advantages == pytest.approx(reward / 3.0, abs=1e-6)
