# PPO hyperparameters in the rl-baselines3-zoo style: one block per env id.
# n_envs, n_timesteps and policy are read by agents/config.py; every other key goes to
# stable_baselines3.PPO unchanged. policy_kwargs is a string holding a dict(...) expression
# (parsed safely, without eval). These are SB3's PPO defaults, split over 4 envs
# (4 x 512 = 2048 steps per rollout): nothing here is tuned to flatter any arm.
SafeExo-v0:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: !!float 3e-4
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
