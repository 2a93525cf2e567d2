"""PPO-Lagrangian as the field knows it: OmniSafe's PPOLag (arm ``ppo_lag``) and CPPOPID (arm
``cppo_pid``) on stable-baselines3's PPO.

What differs from SB3's PPO (and from the older penalised-reward ``lagrangian`` arm):

- a cost critic (:class:`CostActorCriticPolicy`: its own MLP of the value net's sizes, its own
  Adam optimizer at the policy's learning rate) regressed on the cost returns for the same
  epochs and minibatches as PPO's step (without PPO's KL early stop);
- the cost of a step is ``info["cost"]`` (finite, >= 0; an env without it is refused), with its
  own GAE (:class:`agents.training.cost_buffer.CostRolloutBuffer`), bootstrapped by the cost critic
  on
  truncation like SB3 bootstraps the reward;
- the policy step is PPO's clipped objective on ``(A_r − λ·A_c) / (1 + λ)``, with OmniSafe's
  normalisation over the rollout (SB3's per-minibatch normalisation is off);
- λ (:mod:`agents.training.cost_multipliers`) moves before the policy step of each rollout in which
  at
  least one episode finished, from the mean cost ``J_c`` of the episodes that finished since
  the last update: OmniSafe's "once per epoch from ``Metrics/EpCost``" with an epoch of at
  least one episode. With the YAML's 16 envs × 128 steps and 1000-step episodes that is every
  8th rollout (16 000 steps, 16 episodes; OmniSafe's epoch is 20 000 steps). λ is logged as
  ``train/lagrangian_multiplier`` and kept in :attr:`PPOLagrangian.lambda_history`.

``save``/``load`` keep the cost critic, its optimizer, λ and its rule's state.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn
from torch.nn import functional as F

from agents.errors import AgentInputError
from agents.training.cost_buffer import CostRolloutBuffer
from agents.training.cost_multipliers import MULTIPLIER_ARMS, LambdaRule, make_multiplier

__all__ = ["MULTIPLIER_ARMS", "CostActorCriticPolicy", "PPOLagrangian", "make_ppo_lagrangian"]


class CostActorCriticPolicy(ActorCriticPolicy):
    """SB3's actor-critic with a separate cost critic ``cost_value_net`` and its optimizer
    ``cost_optimizer`` (the main optimizer does not hold the cost critic's parameters)."""

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        arch = self.net_arch
        sizes = list(arch.get("vf", [])) if isinstance(arch, dict) else list(arch)
        layers: list[nn.Module] = []
        width = self.features_dim
        for size in sizes:
            layers += [nn.Linear(width, size), self.activation_fn()]
            width = size
        head = nn.Linear(width, 1)
        self.cost_value_net = nn.Sequential(*layers, head)
        if self.ortho_init:
            self.cost_value_net.apply(lambda m: self.init_weights(m, gain=np.sqrt(2)))
            self.init_weights(head, gain=1.0)
        self.cost_optimizer = self.optimizer_class(
            self.cost_value_net.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def predict_cost_values(self, obs: th.Tensor) -> th.Tensor:
        """The cost critic's value of each observation.

        :param obs: a batch of observations.
        :return: values, shape ``(batch, 1)``.
        """
        features = BasePolicy.extract_features(self, obs, self.vf_features_extractor)
        return self.cost_value_net(features)


class PPOLagrangian(PPO):
    """PPO with a cost critic and a Lagrange multiplier (see the module docstring).

    :param policy: ``"MlpPolicy"`` (:class:`CostActorCriticPolicy`) or a subclass of it.
    :param env: the training env; every step's infos carry ``"cost"``.
    :param multiplier: λ and its rule (:func:`agents.training.cost_multipliers.make_multiplier`).
    :param cost_gamma: the cost's discount factor (None: ``gamma``, as OmniSafe's 0.99/0.99).
    :param cost_gae_lambda: the cost's GAE λ (None: ``gae_lambda``).
    :param _init_setup_model: build the networks now (False: SB3's ``load`` does it).
    :param kwargs: :class:`stable_baselines3.PPO`'s other keyword arguments.
    :raises AgentInputError: without a multiplier, with ``normalize_advantage=True`` or with a
        rollout buffer of one's own.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CostActorCriticPolicy}

    def __init__(
        self,
        policy: str | type[CostActorCriticPolicy],
        env: Any,
        multiplier: LambdaRule | None = None,
        cost_gamma: float | None = None,
        cost_gae_lambda: float | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if kwargs.pop("normalize_advantage", False):
            raise AgentInputError(
                "normalize_advantage=True: PPOLagrangian normalises A_r and A_c over the "
                "rollout before combining them (OmniSafe); got normalize_advantage=True"
            )
        for key in ("rollout_buffer_class", "rollout_buffer_kwargs"):
            if key in kwargs:
                raise AgentInputError(f"{key}: PPOLagrangian uses CostRolloutBuffer, got {key}")
        super().__init__(policy, env, normalize_advantage=False, _init_setup_model=False, **kwargs)
        self.multiplier = multiplier
        self.cost_gamma = self.gamma if cost_gamma is None else float(cost_gamma)
        self.cost_gae_lambda = self.gae_lambda if cost_gae_lambda is None else cost_gae_lambda
        self.rollout_buffer_class = CostRolloutBuffer
        self.rollout_buffer_kwargs = {
            "cost_gamma": self.cost_gamma,
            "cost_gae_lambda": float(self.cost_gae_lambda),
        }
        self.lambda_history: list[dict[str, Any]] = []
        self._finished_costs: list[float] = []
        self._running_cost: np.ndarray | None = None
        if _init_setup_model:
            if multiplier is None:
                raise AgentInputError("multiplier: PPOLagrangian needs one, got None")
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        if not isinstance(self.policy, CostActorCriticPolicy):
            raise AgentInputError(
                f"policy must be a CostActorCriticPolicy, got {type(self.policy).__name__}"
            )

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        return [*state_dicts, "policy.cost_optimizer"], tensors

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> Any:
        fresh = reset_num_timesteps or self._last_obs is None or self._running_cost is None
        out = super()._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        if fresh:  # the env was reset: no episode is under way
            self._running_cost = np.zeros(self.n_envs)
            self._finished_costs = []
        return out

    def _step_costs(self, infos: list[dict[str, Any]]) -> np.ndarray:
        costs = np.empty(len(infos))
        for i, info in enumerate(infos):
            if "cost" not in info:
                raise AgentInputError(f"info of env {i} has no 'cost' (keys {sorted(info)})")
            costs[i] = float(info["cost"])
        if not np.all(np.isfinite(costs) & (costs >= 0)):
            raise AgentInputError(f"info['cost'] must be finite and >= 0, got {costs.tolist()}")
        return costs

    def collect_rollouts(
        self, env: Any, callback: Any, rollout_buffer: Any, n_rollout_steps: int
    ) -> bool:
        """SB3's ``OnPolicyAlgorithm.collect_rollouts`` (Box and Discrete actions), plus the
        cost: its critic's values, its truncation bootstrap, its GAE and the episode costs.

        :param env: the training env.
        :param callback: SB3's callback.
        :param rollout_buffer: a :class:`~agents.training.cost_buffer.CostRolloutBuffer`.
        :param n_rollout_steps: steps per env.
        :return: False if a callback stopped the rollout.
        """
        from gymnasium import spaces

        assert self._last_obs is not None and self._running_cost is not None
        policy: CostActorCriticPolicy = self.policy  # type: ignore[assignment]
        policy.set_training_mode(False)
        rollout_buffer.reset()
        if self.use_sde:
            policy.reset_noise(env.num_envs)
        callback.on_rollout_start()
        n_steps = 0
        while n_steps < n_rollout_steps:
            if self.use_sde and self.sde_sample_freq > 0 and n_steps % self.sde_sample_freq == 0:
                policy.reset_noise(env.num_envs)
            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
                actions, values, log_probs = policy(obs_tensor)
                cost_values = policy.predict_cost_values(obs_tensor)
            actions = actions.cpu().numpy()
            clipped = actions
            if isinstance(self.action_space, spaces.Box):
                if policy.squash_output:
                    clipped = policy.unscale_action(clipped)
                else:
                    clipped = np.clip(actions, self.action_space.low, self.action_space.high)
            new_obs, rewards, dones, infos = env.step(clipped)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)
            costs = self._step_costs(infos)
            self._running_cost += costs
            for idx, done in enumerate(dones):
                if not done:
                    continue
                self._finished_costs.append(float(self._running_cost[idx]))
                self._running_cost[idx] = 0.0
                terminal = infos[idx].get("terminal_observation")
                if terminal is not None and infos[idx].get("TimeLimit.truncated", False):
                    terminal_obs = policy.obs_to_tensor(terminal)[0]
                    with th.no_grad():
                        rewards[idx] += self.gamma * policy.predict_values(terminal_obs)[0]
                        boot = policy.predict_cost_values(terminal_obs)[0]
                    costs[idx] += self.cost_gamma * float(boot)
            rollout_buffer.add_cost(costs, cost_values)
            rollout_buffer.add(
                self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs
            )
            self._last_obs = new_obs
            self._last_episode_starts = dones
        with th.no_grad():
            last_obs = obs_as_tensor(new_obs, self.device)  # type: ignore[arg-type]
            values = policy.predict_values(last_obs)
            cost_values = policy.predict_cost_values(last_obs)
        rollout_buffer.compute_returns_and_advantage(
            last_values=values, dones=dones, last_cost_values=cost_values
        )
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def update_multiplier(self) -> float:
        """Move λ from the episodes finished since the last update (none: λ stays), log it
        and append it to :attr:`lambda_history`.

        :return: λ for this rollout's policy step.
        """
        assert self.multiplier is not None
        if self._finished_costs:
            episode_cost: float | None = float(np.mean(self._finished_costs))
            self.multiplier.update(episode_cost)
            self.logger.record("train/episode_cost", episode_cost)
            self.lambda_history.append(
                {
                    "timesteps": int(self.num_timesteps),
                    "lambda": float(self.multiplier.value),
                    "episode_cost": episode_cost,
                    "episodes": len(self._finished_costs),
                }
            )
            self._finished_costs = []
        lam = float(self.multiplier.value)
        self.logger.record("train/lagrangian_multiplier", lam)
        return lam

    def _train_cost_critic(self) -> None:
        policy: CostActorCriticPolicy = self.policy  # type: ignore[assignment]
        buffer: CostRolloutBuffer = self.rollout_buffer  # type: ignore[assignment]
        self._update_learning_rate(policy.cost_optimizer)
        obs, targets = buffer.flat_cost_targets()
        obs_t, targets_t = buffer.to_torch(obs), buffer.to_torch(targets)
        policy.set_training_mode(True)
        losses = []
        n = targets.shape[0]
        for _ in range(self.n_epochs):
            order = th.randperm(n)  # torch's generator: seeded by SB3's set_random_seed
            for start in range(0, n, self.batch_size):
                idx = order[start : start + self.batch_size]
                pred = policy.predict_cost_values(obs_t[idx]).flatten()
                loss = F.mse_loss(pred, targets_t[idx])
                policy.cost_optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(policy.cost_value_net.parameters(), self.max_grad_norm)
                policy.cost_optimizer.step()
                losses.append(loss.item())
        self.logger.record("train/cost_value_loss", float(np.mean(losses)))

    def train(self) -> None:
        """λ's update, the cost critic's regression, then PPO's step on the combined
        advantage."""
        lam = self.update_multiplier()
        buffer: CostRolloutBuffer = self.rollout_buffer  # type: ignore[assignment]
        buffer.set_policy_advantage(lam)
        self._train_cost_critic()
        super().train()


def make_ppo_lagrangian(
    arm: str,
    env: Any,
    *,
    cost_limit: float,
    multiplier_settings: Mapping[str, Any] | None = None,
    policy: str = "MlpPolicy",
    **ppo_kwargs: Any,
) -> PPOLagrangian:
    """The learner of an arm from YAML-style settings.

    :param arm: ``"ppo_lag"`` (OmniSafe's PPOLag) or ``"cppo_pid"`` (CPPOPID).
    :param env: the training env (infos carry ``"cost"``).
    :param cost_limit: ``d`` >= 0, in cost per episode.
    :param multiplier_settings: the arm's YAML entry (OmniSafe's names; None: its defaults).
    :param policy: the policy (``"MlpPolicy"``).
    :param ppo_kwargs: PPO's keyword arguments (``agents.training.config.ppo_arguments``), plus
        ``cost_gamma`` and ``cost_gae_lambda``.
    :return: the learner.
    :raises AgentInputError: for another arm or bad settings.
    """
    multiplier = make_multiplier(arm, multiplier_settings, cost_limit)
    return PPOLagrangian(policy, env, multiplier=multiplier, **ppo_kwargs)
