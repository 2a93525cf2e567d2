# PPO hyperparameters in the rl-baselines3-zoo style: one block per env id.
# n_envs, n_timesteps, policy and lagrangian are read by agents/config.py; every other key goes
# to stable_baselines3.PPO unchanged. policy_kwargs is a string holding a dict(...) expression
# (parsed safely, without eval).
#
# How these were chosen (the same for every arm; nothing is tuned to flatter one):
# - Start: SB3's PPO defaults (2048 steps per rollout, batch 64, 10 epochs, lr 3e-4, 64x64
#   nets), which reached return -5.09 on the unshielded arm at 300k steps (seed 0).
# - Training runs through the batched path (agents.SB3VecEnv on the native vector env), where
#   a step of 16 envs costs about one policy forward pass: 16 envs x 128 steps keep the
#   2048-step rollout and make env stepping ~4x cheaper per step.
# - A larger minibatch (256) cuts the cost of an update per sample; a larger learning rate
#   (1e-3) recovers the learning speed. Tuned on the unshielded arm only (seed 0, 300k steps,
#   10 evaluation episodes, eval return / violating steps / training steps/s on a loaded
#   2-core machine):
#     SB3 defaults, 4 x 512, batch 64, lr 3e-4 (DummyVecEnv)  -5.09 / 237 / ~2000
#     16 x 128, batch 256, lr 1e-3 (chosen)                   -5.32 / 236 / ~3650
#     16 x 128, batch 512, lr 1e-3                            -7.28 / 248 / ~3590
SafeExo-v0:
  n_envs: 16
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  n_steps: 128
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  # PPO-Lagrangian (the lagrangian arm; agents/lagrangian.py): the PID Lagrangian of Stooke
  # et al. (2020) with OmniSafe's PIDLag gains. The cost limit d is the --cost-limit option
  # (default 25 per 1000-step episode, OmniSafe's). update: gradient uses lr instead.
  lagrangian:
    update: pid
    lambda_init: 0.0
    lambda_max: 100.0
    kp: 0.1
    ki: 0.01
    kd: 0.01
    ema_alpha_p: 0.95
    ema_alpha_d: 0.95
    d_delay: 10
    lr: 0.05
