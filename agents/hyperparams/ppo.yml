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
# 1000.. and the evaluation episodes 20000..20099; compare reports the training seeds 0..9 on
# the episodes 10000.. (a block of 100 per seed). The tuning commands (benchmarks.tune_ppo,
# benchmarks.bench_options, benchmarks.tune_lagrangian) refuse the reported seeds and episodes.
#
# UNDER THE PROTOCOL (2026-12-24). Every learner got the same tuning budget: 3 candidates x 2
# tuning seeds (1000, 1001) x 600k steps, each run evaluated on the 100 tuning episodes
# 20000..20099, where the clairvoyant optimum inside Omega_c (an upper bound no causal policy
# reaches) returns -5.99. The learners were tuned in this order, each under the choices
# before it:
# 1. PPO's settings, on the unshielded arm only (one set for every arm):
#    `python -m benchmarks.tune_ppo --seeds 2 --eval-episodes 100 --out runs/tuning/ppo
#     --options fast_32x64_b512_e5,fast_16x128_b512_e5,fast_32x64_b1024_e10`
#    The candidates are the three settings below that make the default compare fit its
#    30-minute budget (fewer, larger gradient steps per sample; the settings before the
#    protocol, 16 envs x 128 steps, batch 256, 10 epochs, train at about half their steps/s).
#    Return per seed / loss ratio:
#      32 envs x 64 steps, batch 512, 5 epochs (chosen)    -7.35 -7.82 / 1.265
#      16 envs x 128 steps, batch 512, 5 epochs            -8.45 -10.07 / 1.544
#      32 envs x 64 steps, batch 1024, 10 epochs           -8.54 -8.18 / 1.395
#    (gamma 0.98, 600k steps, lr 1e-3 and 64x64 nets: the pre-protocol choices, kept.)
#    The price of the speed, measured alongside (`--options gamma_0.98_600k`, not a
#    candidate: it does not fit the budget): the settings before the protocol, 16 envs x 128
#    steps, batch 256, 10 epochs, gave -7.14 -7.02 / 1.181, so the faster setting gives up
#    about 7% of the loss ratio on the unshielded arm for about 2x the training steps/s.
# 2. The shield's options, on the shielded arm (with the PPO settings of step 1):
#    `python -m benchmarks.bench_options --seeds 2 --eval-episodes 100 --out
#     runs/tuning/shield --options band_thresholds,thresholds,band_0.1_thresholds`
#    All three switch at the highest sound threshold (b_upper 0: the shield uses
#    min(b_upper, -m) = -0.005, hysteresis 0.01). Return per seed / loss ratio, 0 violations:
#      band r = -0.1 (chosen)                  -9.08 -9.12 / 1.518
#      band r = -0.2 (the choice before)       -9.08 -9.17 / 1.522
#      no band                                 -9.13 -9.49 / 1.553
#    (band -0.1 and -0.2 are within the spread of two seeds; the rule took the best mean.)
# 3. The multipliers of ppo_lag and cppo_pid at d = 0 (see their entries below):
#    `python -m benchmarks.tune_lagrangian --seeds 2 --eval-episodes 100 --out
#     runs/tuning/lagrangian`; the rule (benchmarks.tune_lagrangian.choose): the lowest mean
#    evaluation cost per episode, and among candidates at or below d the best return (none
#    reached d = 0). Return per seed / evaluation cost per episode (mean over the seeds):
#      ppo_lag, lambda lr 0.1 (chosen)                  -7.23 -7.03 / 25.5
#      ppo_lag, lambda lr 0.035 (OmniSafe's)            -7.02 -7.08 / 29.4
#      ppo_lag, lambda lr 0.01                          -7.09 -7.32 / 35.5
#      cppo_pid, PID gains x 1 (OmniSafe's; chosen)     -8.12 -7.62 / 25.5
#      cppo_pid, PID gains x 0.3                        -7.56 -7.26 / 36.3
#      cppo_pid, PID gains x 3                          -9.93 -8.27 / 32.3
# The penalty_pid arm (not in the default compare) keeps OmniSafe's PIDLag gains, untuned.
#
# BEFORE THE PROTOCOL (kept for the record; these figures are on seeds 0..4, now reported,
# and are not evidence). The earlier choices, made the same way on other seeds and episodes:
# (nothing was tuned on a shielded or Lagrangian run)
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
  # BarrierShield keywords of the shielded arm (training and evaluation): chosen under the
  # protocol (the header, step 2). Before the protocol, at the earlier PPO settings:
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
  shield_kwargs: {backup_band_rate: -0.1, b_upper: 0.0, b_lower: -0.01}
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
  # lagrange_cfgs (omnisafe/configs/on-policy/PPOLag.yaml: lambda by Adam from 0.001, no upper
  # bound) with its learning rate tuned under the protocol (the header, step 3): lr 0.1, where
  # OmniSafe's 0.035 is a candidate. d is --cost-limit (default 0; OmniSafe's is 25).
  ppo_lag:
    lagrangian_multiplier_init: 0.001
    lambda_lr: 0.1
    lambda_optimizer: Adam
    lagrangian_upper_bound: null
  # The cppo_pid arm (OmniSafe's CPPOPID): OmniSafe's lagrange_cfgs defaults
  # (omnisafe/configs/on-policy/CPPOPID.yaml), which won the protocol's tuning against the
  # same gains scaled by 0.3 and by 3 (the header, step 3).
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
