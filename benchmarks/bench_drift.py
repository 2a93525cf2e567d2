"""What certifying a drifting stiffness costs: :mod:`shields.drift`'s remainder on bang-bang
episodes, and its per-step time.

For each rate ``ρ`` (0.2, 1 and 4 per second) the exoskeleton is simulated open loop from rest
(classical Runge-Kutta on 50 sub-steps a period, the simulator of
``tests/shields/test_drift.py``) with ``kh(t)`` rate-limited at ``ρ`` inside ``[4, 12]`` (a
triangle wave at the full rate, and random slopes, each twice) under bang-bang forces ``±ū``
(half of them pushing with the stiffness's direction). At every sample it counts the breaches
``B > B̂`` of (35) alone and ``B > B̂ + R``, and reports the mean remainder ``R``.

**The cost table** (``--cost-table``): what certifying a drift costs a controller. For each
``ρ`` of :data:`COST_RATES` (0: a constant stiffness, the shield without the option) the
episodes run with ``kh(t)`` rate-limited at ``ρ`` (``SafeExo-v0``'s
``kh_schedule={"kind": "rate-limited", "rate": ρ}``) behind ``BarrierShield(...,
kh_rate_bound=ρ)``, for the hand-written PI tracker of :mod:`benchmarks.bench_pi` under the
shield's defaults and for PPO under the shielded arm's setting (``shield_kwargs`` of
``agents/hyperparams/ppo.yml``). The columns: the intervention rate (overridden steps per
step), the backup rate, violating steps, ``B̂ + R < B`` breaches (true state at the samples),
monitor flags, the mean return, and two ratios of losses (returns are negative; a ratio is
``return_a / return_b``, how many times ``b``'s loss ``a`` loses):

- ``vs uncertified``: against the same controller on the same drifting episodes behind the
  shield without ``kh_rate_bound`` and with the monitor only warning (``on_inconsistency=
  "warn"``: the shield as it was before either), which is outside its guarantee: its
  ``B̂ < B`` breaches are the ``unc. B̂<B`` column and its monitor flags ``unc. flags`` (with
  the default ``"backup"`` those flags would hold the backup). 1 = certifying the drift
  costs nothing.
- ``loss ratio``: against the certified clairvoyant optimum of
  :mod:`agents.comparison.clairvoyant` on the same seeds (1 = optimal). That oracle assumes a
  constant stiffness, so it is the optimum of the same episodes only at ``ρ = 0``; for
  ``ρ > 0`` the episodes' stiffness moves and no oracle of theirs exists (``n/a``).

The episodes are tuning episodes
(env seeds 20000.. of :class:`agents.comparison.protocol.Protocol`), never reported ones; the
PPO model is ``--model PATH`` or, without it, one shielded run trained here on the tuning seed
1000 with ``safe-exo compare``'s default settings (several minutes).

Usage: ``python -m benchmarks.bench_drift [--quick]`` or ``python -m benchmarks.bench_drift
--cost-table [--model PATH] [--episodes E]`` from the repository root.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safe_exo_env.exo import paper_problem
from shields import synthesize
from shields.drift import DriftBound
from shields.errors import InconsistentDataWarning
from shields.estimator import BatchEstimator, EstimatorModel
from tests.shields.test_drift import H, bang_bang, exo_paths, run_open_loop

RATES = (0.2, 1.0, 4.0)
#: The cost table's rates (1/s); 0 is the constant stiffness.
COST_RATES = (0.0, 0.2, 1.0, 4.0)
#: The tuning seed the cost table's PPO model is trained on (never a reported one).
TUNING_SEED = 1000


def remainder_rows(steps: int, substeps: int, seed: int = 0) -> list[dict[str, float]]:
    """One row per rate: steps, mean ``R``, breaches of (35) alone and of ``B̂ + R``.

    :param steps: periods per episode.
    :param substeps: Runge-Kutta sub-steps per period.
    :param seed: the generator's seed.
    """
    cert = synthesize(paper_problem())
    rows = []
    for rate in RATES:
        rng = np.random.default_rng(seed)
        kinds = ["triangle", "random"] * 2
        a, b, kh = exo_paths(rng, kinds, steps, rate, substeps=substeps)
        u = bang_bang(rng, len(kinds), steps, cert.u_max, kh, substeps=substeps)
        B, b_hat, rem = run_open_loop(cert, a, b, u, rate, substeps=substeps)
        rows.append(
            {
                "rate": rate,
                "samples": int(B[:, 1:].size),
                "mean_R": float(rem[:, 1:].mean()),
                "breaches_35": int((B > b_hat).sum()),
                "breaches_with_R": int((B > b_hat + rem).sum()),
            }
        )
    return rows


def step_times(
    sizes: Sequence[int] = (1, 512), repeats: int = 2000
) -> dict[int, tuple[float, float]]:
    """Microseconds per step of ``DriftBound.update`` and, beside it, of the estimator's own
    update plus ``barrier_bound`` (35), at ``ρ = 1``.

    :param sizes: batch sizes.
    :param repeats: steps timed.
    """
    cert = synthesize(paper_problem())
    out = {}
    for n in sizes:
        rng = np.random.default_rng(n)
        drift = DriftBound.build(cert, H, 1.0, num_envs=n)
        est = BatchEstimator(EstimatorModel.build(cert, H, output_slab=False), n)
        u, y0, y1 = (rng.uniform(-1, 1, n) for _ in range(3))
        t0 = time.perf_counter()
        for _ in range(repeats):
            drift.update(u, y0, y1)
        t1 = time.perf_counter()
        for _ in range(repeats):
            est.update(y0, y1, u)
            est.barrier_bound()
        t2 = time.perf_counter()
        out[n] = ((t1 - t0) / repeats * 1e6, (t2 - t1) / repeats * 1e6)
    return out


def drift_options(rate: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """The env's and the shield's keywords at rate ``ρ`` (none at 0: the constant plant).

    :param rate: ``ρ`` (1/s).
    """
    if rate == 0.0:
        return {}, {}
    return {"kh_schedule": {"kind": "rate-limited", "rate": rate}}, {"kh_rate_bound": rate}


def shielded_episodes(
    act: Callable[[np.ndarray], np.ndarray],
    reset: Callable[[], None],
    rate: float,
    seeds: Sequence[int],
    shield_kwargs: dict[str, Any],
    *,
    certified: bool = True,
) -> dict[str, float]:
    """Run the episodes of ``seeds`` side by side behind ``BarrierShield`` at rate ``ρ``.

    :param act: actions ``(E, 1)`` from observations ``(E, d)`` of every episode.
    :param reset: called once before the episodes (a policy's memory).
    :param rate: ``ρ`` of the env's schedule and the shield's ``kh_rate_bound``.
    :param seeds: one env seed per episode.
    :param shield_kwargs: the shield's other keywords.
    :param certified: give the shield ``kh_rate_bound=ρ`` (False: the env drifts, the shield
        is not told).
    :return: the mean return (the env's own reward), the rates per step, the totals.
    """
    import gymnasium as gym

    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)
    from shields import BarrierShield

    env_kwargs, drift = drift_options(rate)
    drift = drift if certified else {}
    envs = [
        BarrierShield(gym.make("SafeExo-v0", **env_kwargs), **shield_kwargs, **drift) for _ in seeds
    ]
    reset()
    obs = np.stack([env.reset(seed=int(s))[0] for env, s in zip(envs, seeds, strict=True)])
    tally = dict.fromkeys(("steps", "overridden", "backup", "violating", "breaches", "flags"), 0)
    returns = np.zeros(len(envs))
    live = np.ones(len(envs), dtype=bool)
    while live.any():
        actions = act(obs)
        for i in np.flatnonzero(live):
            ob, _, terminated, truncated, info = envs[i].step(actions[i])
            obs[i], s = ob, info["shield"]
            returns[i] += s["raw_reward"]
            x = np.asarray(info["privileged"]["x"])
            B = float(envs[i].certificate.norm(x)) - 1.0
            for key, hit in (
                ("steps", True),
                ("overridden", s["overridden"]),
                ("backup", s["active"]),
                ("violating", info["cost"] > 0.0),
                ("breaches", s["B_hat"] < B - 1e-9),
                ("flags", not s["consistent"]),
            ):
                tally[key] += int(hit)
            live[i] = not (terminated or truncated)
    steps = max(tally["steps"], 1)
    return {
        "return_mean": float(returns.mean()),
        "intervention_rate": tally["overridden"] / steps,
        "backup_rate": tally["backup"] / steps,
        **{k: int(v) for k, v in tally.items()},
    }


def pi_policy(n: int) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[], None]]:
    """The PI tracker of :mod:`benchmarks.bench_pi` for ``n`` episodes side by side.

    :param n: episodes.
    """
    import gymnasium as gym

    from benchmarks.bench_pi import PITracker

    trackers = [PITracker.for_env(gym.make("SafeExo-v0")) for _ in range(n)]

    def act(obs: np.ndarray) -> np.ndarray:
        return np.stack([pi(o) for pi, o in zip(trackers, obs, strict=True)])

    def reset() -> None:
        for pi in trackers:
            pi.reset()

    return act, reset


def trained_model(path: Path) -> Any:
    """One shielded PPO run on :data:`TUNING_SEED`, ``safe-exo compare``'s default settings,
    saved atomically to ``path`` (trained only if ``path`` does not exist).

    :param path: the model archive.
    """
    from stable_baselines3 import PPO

    from agents.comparison.protocol import Protocol, check_tuning_seeds
    from agents.training.config import make_run_config
    from agents.training.train import RunTask, train_model

    if not path.exists():
        config = make_run_config("shielded", TUNING_SEED)
        check_tuning_seeds(Protocol(), [TUNING_SEED], [], n_envs=config.n_envs)
        model, _, _ = train_model(RunTask(config))
        tmp = path.with_name(path.name + ".tmp.zip")
        model.save(tmp)
        tmp.replace(path)
    return PPO.load(path, device="cpu")


def cost_table(model: Any, episodes: int) -> list[dict[str, Any]]:
    """One row per rate and controller (see the module docstring).

    :param model: the PPO model (anything with ``predict``).
    :param episodes: tuning episodes per row (seeds 20000..).
    """
    from agents.comparison.clairvoyant import clairvoyant_returns
    from agents.comparison.protocol import Protocol
    from agents.training.config import shielded_arm_shield_kwargs

    protocol = Protocol()
    seeds = [protocol.tuning_episode_start + i for i in range(episodes)]
    best = float(np.mean(clairvoyant_returns({}, seeds, certified=True)))

    def ppo(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    rows = []
    for rate in COST_RATES:
        for name, policy, kwargs in (
            ("PI", lambda: pi_policy(len(seeds)), {}),
            ("PPO", lambda: (ppo, lambda: None), shielded_arm_shield_kwargs()),
        ):
            row = shielded_episodes(*policy(), rate, seeds, kwargs)
            row.update(rate=rate, controller=name, clairvoyant=best)
            row["loss_ratio"] = row["return_mean"] / best if rate == 0.0 else None
            plain = row
            if rate > 0.0:  # the same drifting episodes behind the uncertified shield
                warn = {**kwargs, "on_inconsistency": "warn"}
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", InconsistentDataWarning)
                    plain = shielded_episodes(*policy(), rate, seeds, warn, certified=False)
            row["uncertified_breaches"] = plain["breaches"]
            row["uncertified_flags"] = plain["flags"]
            row["vs_uncertified"] = row["return_mean"] / plain["return_mean"]
            rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table.

    :param argv: the arguments (None: ``sys.argv[1:]``).
    :return: 0.
    """
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_drift")
    parser.add_argument("--quick", action="store_true", help="1,000 steps at 20 sub-steps")
    parser.add_argument("--cost-table", action="store_true", help="ρ against cost, PI and PPO")
    parser.add_argument("--model", type=Path, help="the shielded PPO model (default: train one)")
    parser.add_argument("--episodes", type=int, default=10, help="tuning episodes per row")
    args = parser.parse_args(argv)
    if args.cost_table:
        path = args.model or Path("runs") / f"bench_drift_ppo_seed{TUNING_SEED}.zip"
        rows = cost_table(trained_model(path), args.episodes)
        print(
            f"{args.episodes} tuning episodes (env seeds 20000..), kh(t) rate-limited at ρ, "
            f"BarrierShield(kh_rate_bound=ρ); PPO model {path}"
        )
        print("| ρ (1/s) | controller | interventions | backup | violating | B̂+R<B | flags | "
              "return | vs uncertified | unc. B̂<B | unc. flags | loss ratio |")  # fmt: skip
        print("|---" * 12 + "|")
        for r in rows:
            ratio = "n/a" if r["loss_ratio"] is None else f"{r['loss_ratio']:.3f}"
            print(
                f"| {r['rate']:g} | {r['controller']} | {100 * r['intervention_rate']:.1f}% | "
                f"{100 * r['backup_rate']:.1f}% | {r['violating']} | {r['breaches']} | "
                f"{r['flags']} | {r['return_mean']:.2f} | {r['vs_uncertified']:.3f} | "
                f"{r['uncertified_breaches']} | {r['uncertified_flags']} | {ratio} |"
            )
        print(f"clairvoyant optimum inside Ω_c (ρ = 0): mean return {rows[0]['clairvoyant']:.3f}")
        return 0
    # RK4 at h/50 is exact to ~1e-13 here (|λ| δ ≤ 0.005); B is compared at the samples
    steps, substeps = (1000, 20) if args.quick else (3000, 50)
    print(f"bang-bang, open loop from rest, dt = {H}, {substeps} sub-steps, 4 episodes a rate")
    print("rate (1/s) | samples | mean R | B > B̂ (35) | B > B̂ + R")
    for row in remainder_rows(steps, substeps):
        print(
            f"{row['rate']:10.1f} | {row['samples']:7d} | {row['mean_R']:.4f} | "
            f"{row['breaches_35']:10d} | {row['breaches_with_R']:9d}"
        )
    for n, (drift_us, est_us) in step_times().items():
        print(f"N = {n}: DriftBound.update {drift_us:.1f} µs/step; estimator + (35) {est_us:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
