"""How the PPO hyperparameters of ``agents/hyperparams/ppo.yml`` were chosen: candidates on the
unshielded arm, on tuning episodes that no comparison reports.

Run ``python -m benchmarks.tune_ppo [--seeds K] [--workers W] [--out DIR] [--options A,B]``
from the repository root. Each candidate sets some PPO keywords and the training length over
:data:`BASE` (the YAML before tuning: gamma 0.99, 300k steps), whatever the YAML holds now,
and trains the ``unshielded`` arm on the protocol's tuning seeds ``1000..1000+K−1``; it is
evaluated on its tuning episodes ``20000..`` (:class:`agents.comparison.protocol.Protocol`),
and a seed or episode that a comparison reports is refused
(:func:`agents.comparison.protocol.check_tuning_seeds`), so the comparison's figures are not
tuned on. (The YAML's choices were made before this protocol, on seeds 0..1, now reported:
see its header.) Only the unshielded arm is tuned (the rule of the
comparison: one set of hyperparameters, chosen without looking at the shielded arm), and the
chosen set serves every arm. The table gives the return and its loss ratio to the clairvoyant
optimum inside ``Ω_c`` on the same episodes. With ``--out`` finished runs are kept and reused.
"""

from __future__ import annotations

from collections.abc import Sequence

from benchmarks import bench_options
from benchmarks.bench_options import Option

#: The first env seed of the tuning episodes (the protocol's; compare reports 10000, ...).
TUNING_SEED_BASE = bench_options.PROTOCOL.tuning_episode_start
#: candidate name -> the unshielded arm with these PPO keywords.
_NET = {"net_arch": {"pi": [64, 64], "vf": [64, 64]}}
#: What each candidate is measured against: the YAML before tuning (gamma 0.99, 300k steps, 16
#: envs x 128 steps per rollout, batch 256, 10 epochs), every key a candidate may change
#: spelled out, so that a candidate is the same run whatever the YAML holds now.
BASE = {"gamma": 0.99, "n_envs": 16, "n_steps": 128, "batch_size": 256, "n_epochs": 10}
BASE_STEPS = 300_000


def _candidate(what: str, steps: int = BASE_STEPS, **overrides: object) -> Option:
    return Option("unshielded", what, overrides={**BASE, **overrides}, timesteps=steps)


#: candidate name -> the unshielded arm with these PPO keywords (absolute, so that a rerun
#: measures the same candidates whatever the YAML holds now).
CANDIDATES: dict[str, Option] = {
    "yaml": _candidate("the YAML before tuning: gamma 0.99, 300k steps"),
    "log_std_-1": _candidate(
        "initial action noise std e^-1 = 0.37 (log_std_init -1)",
        policy_kwargs={**_NET, "log_std_init": -1.0},
    ),
    "log_std_-2": _candidate(
        "initial action noise std e^-2 = 0.14 (log_std_init -2)",
        policy_kwargs={**_NET, "log_std_init": -2.0},
    ),
    "sde": _candidate(
        "gSDE exploration (use_sde, sde_sample_freq 4, log_std_init -2), rl-zoo's habit",
        use_sde=True,
        sde_sample_freq=4,
        policy_kwargs={**_NET, "log_std_init": -2.0},
    ),
    "gamma_0.98": _candidate("gamma 0.98", gamma=0.98),
    "steps_600k": _candidate("600k steps", steps=600_000),
    "gamma_0.98_600k": _candidate("gamma 0.98, 600k steps (chosen)", 600_000, gamma=0.98),
    "gamma_0.97_600k": _candidate("gamma 0.97, 600k steps", 600_000, gamma=0.97),
    "gamma_0.95_600k": _candidate("gamma 0.95, 600k steps", 600_000, gamma=0.95),
    "lin_lr_600k": _candidate(
        "gamma 0.98, 600k steps, learning rate 1e-3 decayed linearly to 0 (lin_1e-3)",
        600_000,
        gamma=0.98,
        learning_rate="lin_1e-3",
    ),
    "gamma_0.98_32envs": _candidate(
        "gamma 0.98, 32 envs x 64 steps per rollout", gamma=0.98, n_envs=32, n_steps=64
    ),
    "gamma_0.98_32envs_600k": _candidate(
        "gamma 0.98, 32 envs x 64 steps per rollout, 600k steps",
        600_000,
        gamma=0.98,
        n_envs=32,
        n_steps=64,
    ),
    # Issue 19: the default compare must finish in about 30 min on 2 cores, which the YAML's
    # 16 envs x 128 steps, batch 256, 10 epochs (about 2.9k shielded steps/s per worker on a
    # slowed machine) do not reach. Three settings that do (1.9x to 2.3x its steps/s, fewer
    # and larger gradient steps per sample), tuned under the protocol with the budget every
    # learner gets: 3 candidates x 2 tuning seeds x 600k steps, 100 tuning episodes each.
    "fast_32x64_b512_e5": _candidate(
        "gamma 0.98, 600k, 32 envs x 64 steps, batch 512, 5 epochs",
        600_000,
        gamma=0.98,
        n_envs=32,
        n_steps=64,
        batch_size=512,
        n_epochs=5,
    ),
    "fast_16x128_b512_e5": _candidate(
        "gamma 0.98, 600k, 16 envs x 128 steps, batch 512, 5 epochs",
        600_000,
        gamma=0.98,
        batch_size=512,
        n_epochs=5,
    ),
    "fast_32x64_b1024_e10": _candidate(
        "gamma 0.98, 600k, 32 envs x 64 steps, batch 1024, 10 epochs",
        600_000,
        gamma=0.98,
        n_envs=32,
        n_steps=64,
        batch_size=1024,
        n_epochs=10,
    ),
}


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m benchmarks.tune_ppo [--seeds K] [--workers W] [--out DIR] [--options ...]``.

    :param argv: the arguments (None: ``sys.argv``).
    """
    bench_options.main(
        argv,
        table=CANDIDATES,
        eval_seed_base=TUNING_SEED_BASE,
        description=__doc__.splitlines()[0],
    )


if __name__ == "__main__":
    main()
