"""The rollout buffer of the PPO-Lagrangian arms: rewards and costs, each with its own critic
values, GAE advantages and returns, and the advantage the policy step uses.

As in OmniSafe's ``OnPolicyBuffer``: GAE(γ, λ_GAE) for the reward and GAE(γ_c, λ_GAE,c) for the
cost (one implementation, :func:`gae`, serves both); over the whole rollout the reward
advantage is standardised, ``(A_r − mean) / (std + 1e-8)``, and the cost advantage only
centred, ``A_c − mean`` (so an all-zero cost gives an all-zero ``A_c``, not 0/0); the policy
step uses :func:`combined_advantage` ``(A_r − λ·A_c) / (1 + λ)``, which for λ >= 0 never
divides by less than 1.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.buffers import RolloutBuffer

__all__ = ["ADV_EPS", "CostRolloutBuffer", "combined_advantage", "gae", "standardized"]

#: OmniSafe's epsilon of the reward advantage's standardisation.
ADV_EPS = 1e-8


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    episode_starts: np.ndarray,
    last_values: np.ndarray,
    dones: np.ndarray,
    gamma: float,
    gae_lambda: float,
) -> np.ndarray:
    """Generalised advantage estimation over a rollout of ``n_envs`` columns.

    ``δ_t = r_t + γ·V_{t+1}·(1 − done_t) − V_t``, ``A_t = δ_t + γ·λ·(1 − done_t)·A_{t+1}``,
    where ``done_t`` is the next step's ``episode_starts`` (the last step's ``dones``) and the
    value after the last step is ``last_values``. A truncated episode's bootstrap is already in
    ``rewards`` (SB3's convention).

    :param rewards: ``(n_steps, n_envs)``.
    :param values: the critic's values, ``(n_steps, n_envs)``.
    :param episode_starts: 1 where a step starts an episode, ``(n_steps, n_envs)``.
    :param last_values: values of the observations after the rollout, ``(n_envs,)``.
    :param dones: whether the last step ended an episode, ``(n_envs,)``.
    :param gamma: discount factor.
    :param gae_lambda: GAE's λ.
    :return: the advantages ``A_t``, ``(n_steps, n_envs)``; the returns are ``A + values``.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    n_steps = rewards.shape[0]
    advantages = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[1:])
    for step in reversed(range(n_steps)):
        if step == n_steps - 1:
            not_done = 1.0 - np.asarray(dones, dtype=np.float64)
            next_values = np.asarray(last_values, dtype=np.float64)
        else:
            not_done = 1.0 - np.asarray(episode_starts[step + 1], dtype=np.float64)
            next_values = values[step + 1]
        delta = rewards[step] + gamma * next_values * not_done - values[step]
        last = delta + gamma * gae_lambda * not_done * last
        advantages[step] = last
    return advantages


def standardized(reward_adv: np.ndarray, cost_adv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OmniSafe's normalisation over the rollout: reward advantage standardised (population
    std + :data:`ADV_EPS`), cost advantage centred.

    :param reward_adv: ``A_r``.
    :param cost_adv: ``A_c``.
    :return: the normalised ``(A_r, A_c)``.
    """
    reward_adv = np.asarray(reward_adv, dtype=np.float64)
    cost_adv = np.asarray(cost_adv, dtype=np.float64)
    reward = (reward_adv - reward_adv.mean()) / (reward_adv.std() + ADV_EPS)
    return reward, cost_adv - cost_adv.mean()


def combined_advantage(reward_adv: np.ndarray, cost_adv: np.ndarray, lam: float) -> np.ndarray:
    """The advantage of the policy step of PPOLag and CPPOPID: ``(A_r − λ·A_c) / (1 + λ)``.

    :param reward_adv: ``A_r``.
    :param cost_adv: ``A_c``.
    :param lam: λ >= 0.
    :return: the combined advantage.
    :raises ValueError: for a negative or non-finite λ.
    """
    if not (np.isfinite(lam) and lam >= 0):
        raise ValueError(f"lam must be a finite float >= 0, got {lam!r}")
    return (np.asarray(reward_adv) - lam * np.asarray(cost_adv)) / (1.0 + lam)


class CostRolloutBuffer(RolloutBuffer):
    """SB3's rollout buffer with the cost's own columns (``costs``, ``cost_values``,
    ``cost_advantages``, ``cost_returns``) and the reward's raw advantage kept in
    ``reward_advantages`` (``advantages`` receives the combined one before the policy step).

    :param args: :class:`~stable_baselines3.common.buffers.RolloutBuffer`'s arguments.
    :param cost_gamma: discount factor of the cost.
    :param cost_gae_lambda: GAE's λ of the cost.
    :param kwargs: its keyword arguments.
    """

    def __init__(self, *args: object, cost_gamma: float, cost_gae_lambda: float, **kwargs: object):
        self.cost_gamma = float(cost_gamma)
        self.cost_gae_lambda = float(cost_gae_lambda)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def reset(self) -> None:
        """Empty the buffer (SB3's columns and the cost's)."""
        shape = (self.buffer_size, self.n_envs)
        self.costs = np.zeros(shape, dtype=np.float32)
        self.cost_values = np.zeros(shape, dtype=np.float32)
        self.cost_advantages = np.zeros(shape, dtype=np.float32)
        self.cost_returns = np.zeros(shape, dtype=np.float32)
        self.reward_advantages = np.zeros(shape, dtype=np.float32)
        super().reset()

    def add_cost(self, cost: np.ndarray, cost_value: th.Tensor) -> None:
        """Store the cost and cost value of the step that the next :meth:`add` stores.

        :param cost: the step's cost per env (a truncation's bootstrap included).
        :param cost_value: the cost critic's value of the step's observation.
        """
        self.costs[self.pos] = np.asarray(cost, dtype=np.float32)
        self.cost_values[self.pos] = cost_value.clone().cpu().numpy().flatten()

    def compute_returns_and_advantage(
        self,
        last_values: th.Tensor,
        dones: np.ndarray,
        last_cost_values: th.Tensor | None = None,
    ) -> None:
        """GAE advantages and returns of the reward and of the cost (:func:`gae`).

        :param last_values: reward values after the rollout.
        :param dones: whether each env's last step ended its episode.
        :param last_cost_values: cost values after the rollout.
        :raises ValueError: without ``last_cost_values``.
        """
        if last_cost_values is None:
            raise ValueError("CostRolloutBuffer needs last_cost_values (the cost critic's)")
        last_r = last_values.clone().cpu().numpy().flatten()
        last_c = last_cost_values.clone().cpu().numpy().flatten()
        starts = self.episode_starts
        adv_r = gae(self.rewards, self.values, starts, last_r, dones, self.gamma, self.gae_lambda)
        adv_c = gae(
            self.costs,
            self.cost_values,
            starts,
            last_c,
            dones,
            self.cost_gamma,
            self.cost_gae_lambda,
        )
        self.reward_advantages = adv_r.astype(np.float32)
        self.advantages = adv_r.astype(np.float32)
        self.returns = (adv_r + self.values).astype(np.float32)
        self.cost_advantages = adv_c.astype(np.float32)
        self.cost_returns = (adv_c + self.cost_values).astype(np.float32)

    def set_policy_advantage(self, lam: float) -> None:
        """Put :func:`combined_advantage` of the normalised advantages (:func:`standardized`)
        into ``advantages``, the column SB3's PPO step reads.

        :param lam: λ >= 0.
        """
        reward, cost = standardized(self.reward_advantages, self.cost_advantages)
        self.advantages = combined_advantage(reward, cost, lam).astype(np.float32)

    def flat_cost_targets(self) -> tuple[np.ndarray, np.ndarray]:
        """Observations and cost returns as ``(n_steps·n_envs, ...)`` rows (SB3's env-major
        order), for the cost critic's regression.

        :return: ``(observations, cost_returns)``.
        :raises RuntimeError: once SB3's :meth:`get` has flattened the observations.
        """
        if self.generator_ready:
            raise RuntimeError("flat_cost_targets must come before the buffer's get()")
        return self.swap_and_flatten(self.observations), self.swap_and_flatten(
            self.cost_returns
        ).reshape(-1)
