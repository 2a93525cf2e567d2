# PPO hyperparameters in the rl-baselines3-zoo style: one block per env id.
# n_envs, n_timesteps, policy, env_kwargs, shield_kwargs and the multiplier entries (penalty_pid,
# ppo_lag, cppo_pid) are read by agents/training/config.py; every other key goes to
# stable_baselines3.PPO unchanged. policy_kwargs is a string holding a dict(...) expression
# (parsed safely, without eval). This packaged file is the one home of every tuned number:
# agents/verification/targets.py reads the shielded arm's shield_kwargs from it (verify checks
# that setting), and a run's multiplier entry is completed from its own
# (agents.training.config.multiplier_settings).
#
# The protocol (agents/comparison/protocol.py, issue 19): tuning runs use the training seeds
# 1000..1004 and the evaluation episodes 20000..20099; compare reports the training seeds 0..9
# on the episodes 10000.. (a block of 100 per seed). The tuning commands (benchmarks.tune_ppo,
# benchmarks.bench_options) now refuse the reported seeds and episodes.
#
# PRE-PROTOCOL: every choice below except the multiplier entries was made before that protocol,
# on training seeds 0..4 (now reported seeds) and, for the backup band, on compare's own
# evaluation episodes 10000..10009. They have NOT been re-made under the protocol yet (re-tuning
# with `python -m benchmarks.tune_ppo` and `python -m benchmarks.bench_options` on the tuning
# seeds is pending); the figures reported with them are therefore not free of selection on the
# reported runs. The multiplier entries are OmniSafe's defaults, not tuned at all.
#
# How these were chosen (before the protocol; the same for every arm; nothing was tuned on a
# shielded or Lagrangian run):
# - Start: SB3's PPO defaults (2048 steps per rollout, batch 64, 10 epochs, lr 3e-4, 64x64
#   nets), which reached return -5.09 on the unshielded arm at 300k steps (seed 0).
# - Training runs through the batched path (agents.SB3VecEnv on the native vector env), where
#   a step of 16 envs costs about one policy forward pass: 16 envs x 128 steps keep the
#   2048-step rollout and make env stepping ~4x cheaper per step. A larger minibatch (256)
#   cuts the cost of an update per sample; a larger learning rate (1e-3) recovers the
#   learning speed (unshielded, seed 0, 300k steps: -5.32 vs -5.09, at 1.8x the steps/s).
# - Then `python -m benchmarks.tune_ppo --seeds 2` (unshielded arm only, seeds 0 and 1 -- now
#   reported seeds -- evaluated on the episodes 20000..20009), loss ratio to the clairvoyant
#   optimum inside Omega_c on those episodes (an upper bound that knows the true stiffness and
#   the whole reference; no causal policy reaches 1):
#     as above (gamma 0.99, 300k steps)                1.275
#     log_std_init -1 / -2                             1.258 / 4.10
#     gSDE (use_sde, sde_sample_freq 4, log_std -2)    1.371
#     gamma 0.98                                       1.207
#     600k steps                                       1.198
#     gamma 0.98, 600k steps (chosen)                  1.188
#     gamma 0.98, 32 envs x 64 steps, 300k / 600k      1.226 / 1.245
#   and later (`--options gamma_0.98_600k,gamma_0.97_600k,gamma_0.95_600k,lin_lr_600k`,
#   all at 600k steps; gamma 0.98 re-measured at 1.19 in the same runs):
#     gamma 0.97 / 0.95                                1.22 / 1.31
#     gamma 0.98, learning rate lin_1e-3 (linear decay)  1.17 (within the spread of two
#       seeds: not taken)
SafeExo-v0:
  n_envs: 32
  n_timesteps: !!float 6e5
  policy: 'MlpPolicy'
  n_steps: 64
  batch_size: 512
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  # gymnasium.make keywords of every arm's env (none: SafeExo-v0's defaults).
  env_kwargs: {}
  # BarrierShield keywords of the shielded arm (training and evaluation), chosen by
  # measurement on the shielded arm at these settings (600k steps):
  # PRE-PROTOCOL (see the header):
  # - The backup band (r = -0.2): seeds 0 and 1, compare's evaluation episodes
  #   (`python -m benchmarks.bench_options --timesteps 600000 --options slab,band`), loss
  #   ratio 1.26 with the band, 1.29 without (at 300k steps 1.35 against 1.32: within the
  #   spread of two seeds). The paper's backup (no band) stays BarrierShield's own default.
  # - The switch threshold as high as the sampled-data margin allows: b_upper 0 (the shield
  #   uses min(b_upper, -m), here -0.005, instead of the paper's -0.01), hysteresis width
  #   kept at 0.01. Chosen on the episodes 20000.. (`--eval-seed-base 20000`, seeds 0..4):
  #   loss ratio 1.23 against 1.25 for the band alone. Rows measured there alongside and
  #   not taken (3 seeds unless noted; `--options` names of bench_options): band r = -0.1 /
  #   -0.3 (5 seeds) 1.26 / 1.24, no band 1.26, observe B-hat and the mode 1.26, and the
  #   filter state too 1.27, hysteresis 0.001 1.25 (with b_upper 0: 1.28, 5 seeds), and a
  #   shield-aware PPO update (the applied action and its log-probability stored in the
  #   rollout buffer on overridden steps, 5 seeds) 1.26; that update is not part of the
  #   package.
  shield_kwargs: {backup_band_rate: -0.2, b_upper: 0.0, b_lower: -0.01}
  # The penalty_pid arm (PPO on r - lambda*cost with one critic, lambda moved after every
  # rollout; agents/training/lagrangian.py; called `lagrangian` before issue 19): the PID
  # Lagrangian of Stooke et al. (2020) with OmniSafe's PIDLag gains, not tuned. The cost limit d
  # is the --cost-limit option (default 0). update: gradient uses lr instead.
  penalty_pid:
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
  # The ppo_lag arm (OmniSafe's PPOLag, agents/training/ppo_lagrangian.py): OmniSafe's
  # lagrange_cfgs defaults (omnisafe/configs/on-policy/PPOLag.yaml), not tuned: lambda by Adam,
  # lr 0.035, from 0.001, no upper bound. d is --cost-limit (default 0; OmniSafe's is 25).
  ppo_lag:
    lagrangian_multiplier_init: 0.001
    lambda_lr: 0.035
    lambda_optimizer: Adam
    lagrangian_upper_bound: null
  # The cppo_pid arm (OmniSafe's CPPOPID): OmniSafe's lagrange_cfgs defaults
  # (omnisafe/configs/on-policy/CPPOPID.yaml), not tuned.
  cppo_pid:
    pid_kp: 0.1
    pid_ki: 0.01
    pid_kd: 0.01
    pid_d_delay: 10
    pid_delta_p_ema_alpha: 0.95
    pid_delta_d_ema_alpha: 0.95
    sum_norm: true
    diff_norm: false
    penalty_max: 100.0
    lagrangian_multiplier_init: 0.001
