"""The held-out evaluation curve: the batched episodes equal the single-env evaluation, every
point is the evaluation of the policy of that step, training is the same with or without the
curve, a resumed run's curve has each point once, and λ is read from whatever holds it."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import pytest
import torch as th
from stable_baselines3 import PPO

from agents.errors import AgentInputError
from agents.training import metrics
from agents.training.config import make_run_config
from agents.training.curve_settings import CurveSettings
from agents.training.envs import make_env, make_vec_env
from agents.training.eval_curve import EvalCurveCallback, curve_point
from agents.training.evaluation import evaluate, run_episodes
from agents.training.sb3_vec import SB3VecEnv
from agents.training.train import RunTask, execute_task, train_model
from tests.agents.training.test_resume import Interrupt

TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 2}  # 2 envs: 64 steps per rollout
TIGHT = {"y_max": 0.05}  # random actions violate |y| <= y_max often


def small(arm: str, every: int, **kw):
    kw.setdefault("env_kwargs", TIGHT if arm != "shielded" else None)
    config = make_run_config(
        arm, 2, timesteps=384, n_envs=2, eval_episodes=2, max_episode_steps=50, overrides=TINY, **kw
    )
    return dataclasses.replace(config, curve=CurveSettings(every, 30_000, 6))


def _per_episode(episodes) -> list[dict]:
    return [dataclasses.asdict(e) for e in episodes]


def one_after_another(model, config, *, shielded: bool) -> list[dict]:
    """The oracle: each episode on its own single env (``BarrierShield`` when shielded), in
    turn, to its end."""
    out = []
    for seed in config.eval_seeds:
        env = make_env(config, shielded=shielded, training=False)
        obs, _ = env.reset(seed=seed)
        cost, reward, err, over, done = [], [], [], [], False
        while not done:
            action, _ = model.predict(obs[None], deterministic=True)
            obs, r, terminated, truncated, info = env.step(action[0])
            cost.append(metrics.step_cost(info))
            reward.append(metrics.task_reward(float(r), info))
            err.append(float(info["tracking_error"]))
            over.append(metrics.step_overridden(info))
            done = terminated or truncated
        env.close()
        out.append(dataclasses.asdict(metrics.episode_metrics(cost, reward, err, over)))
    return out


@pytest.mark.parametrize(
    ("arm", "env_kwargs"),
    [
        ("shielded", None),
        ("unshielded", {"y_max": 0.05, "terminate_on_violation": True}),  # ragged episodes
    ],
)
def test_the_batched_evaluation_equals_single_envs_run_one_after_another(arm, env_kwargs) -> None:
    config = dataclasses.replace(
        make_run_config(
            arm, 0, n_envs=2, eval_episodes=5, max_episode_steps=80, env_kwargs=env_kwargs
        ),
        eval_seed_base=30_000,
    )
    shielded = arm == "shielded"
    model = PPO("MlpPolicy", SB3VecEnv(make_vec_env(config, 1, shielded=shielded)), seed=4)
    if env_kwargs:  # a push that breaks the small force limit, sooner for a stiffer human
        with th.no_grad():
            model.policy.action_net.bias.fill_(0.3)
    single = one_after_another(model, config, shielded=shielded)
    venv = make_vec_env(config, 5, shielded=shielded)
    batched = _per_episode(run_episodes(model, venv, config.eval_seeds))
    assert len(batched) == 5
    for a, b in zip(batched, single, strict=True):
        # a batched float32 forward pass rounds apart from a one-row one, by ~1e-8 relative
        assert a["length"] == b["length"]
        assert a == pytest.approx(b, rel=1e-6, abs=1e-9)
    assert evaluate(model, config, shielded=shielded)["per_episode"] == batched
    if env_kwargs:  # episodes ended at different steps, each counted up to its own end
        assert len({e["length"] for e in batched}) > 1 and min(e["length"] for e in batched) < 80
    with pytest.raises(AgentInputError, match="5 sub-envs"):
        run_episodes(model, venv, config.eval_seeds[:4])


def test_each_point_is_the_evaluation_of_the_policy_of_its_step(tmp_path: Path) -> None:
    config = small("shielded", every=128)
    task = RunTask(config, checkpoint_dir=str(tmp_path), checkpoint_freq=128)
    output = execute_task(task)
    curve = output.result["train"]["eval_curve"]
    assert [p["timesteps"] for p in curve["points"]] == [128 * k for k in range(4)]
    assert curve["episode_seeds"] == [30_000, 30_005] and curve["shielded"] is True
    assert curve["lambda"] == [] and all("lambda" not in p for p in curve["points"])
    assert output.result["timing"]["eval_curve_wall_s"] > 0
    venv = make_vec_env(config, 6, shielded=True)
    archives = {
        128: (tmp_path / "model_128_steps.zip").read_bytes(),
        256: (tmp_path / "model_256_steps.zip").read_bytes(),
        384: output.model_zip,
    }
    for point in curve["points"][1:]:
        model = PPO.load(io.BytesIO(archives[point["timesteps"]]), device="cpu")
        expected = curve_point(run_episodes(model, venv, config.curve.seeds))
        assert {k: point[k] for k in expected} == expected
    # the shield keeps its own arm's curve free of violations
    assert all(p["cost_mean"] == 0.0 for p in curve["points"])


def test_training_is_the_same_with_or_without_the_curve() -> None:
    with_curve = execute_task(RunTask(small("penalty", every=64))).result
    without = execute_task(RunTask(small("penalty", every=0))).result
    curve = with_curve["train"].pop("eval_curve")
    assert "eval_curve" not in without["train"]
    assert without["timing"]["eval_curve_wall_s"] is None
    for key in ("train", "eval"):
        assert json.dumps(with_curve[key], sort_keys=True) == json.dumps(
            without[key], sort_keys=True
        )
    assert len(curve["points"]) == 384 // 64 + 1
    # the penalty arm's price is the fixed λ, at every rollout start and at the end
    assert {s["lambda"] for s in curve["lambda"]} == {with_curve["config"]["penalty_lambda"]}
    assert with_curve["train"]["cost_total"] > 0


def test_a_resumed_run_has_every_point_once_and_the_same_curve(tmp_path: Path) -> None:
    config = small("penalty_pid", every=64, cost_limit=0.0)
    uninterrupted = execute_task(RunTask(config)).result["train"]
    task = RunTask(config, checkpoint_dir=str(tmp_path), checkpoint_freq=128)
    # stopped at step 331: the point at 320 was measured after the checkpoint at 256
    with pytest.raises(KeyboardInterrupt):
        train_model(task, extra_callbacks=[Interrupt(at=330)])
    resumed = execute_task(task).result["train"]
    assert resumed["resumed_from"] == 256
    assert resumed["eval_curve"] == uninterrupted["eval_curve"]
    steps = [p["timesteps"] for p in resumed["eval_curve"]["points"]]
    assert steps == list(range(0, 385, 64))
    lambdas = resumed["eval_curve"]["lambda"]
    assert [s["timesteps"] for s in lambdas] == list(range(0, 385, 64))
    # λ is the multiplier the Lagrangian callback moved: it rose with the violations
    assert lambdas[-1]["lambda"] == resumed["lagrangian"]["final_lambda"] > 0
    assert resumed["eval_curve"]["points"][-1]["lambda"] == lambdas[-1]["lambda"]


def test_a_curve_needs_a_period_and_its_settings_are_checked() -> None:
    with pytest.raises(AgentInputError, match="every must be > 0"):
        EvalCurveCallback(small("unshielded", every=0))
    for bad, name in (({"every": -1}, "every"), ({"episodes": 0}, "episodes")):
        with pytest.raises(AgentInputError, match=f"curve {name} must be an int"):
            CurveSettings(**bad)


def test_lambda_of_a_cost_critic_learner_is_its_multiplier() -> None:
    from agents.training.ppo_lagrangian import make_ppo_lagrangian

    config = small("unshielded", every=64)
    venv = SB3VecEnv(make_vec_env(config, 2, shielded=False))
    model = make_ppo_lagrangian(
        "cppo_pid", venv, cost_limit=0.0, n_steps=32, batch_size=32, n_epochs=1, seed=0
    )
    curve = EvalCurveCallback(config)
    model.learn(256, callback=curve)
    samples = curve.summary()["lambda"]
    assert [s["timesteps"] for s in samples] == list(range(0, 257, 64))
    assert samples[-1]["lambda"] == model.multiplier.value > 0  # the violations raised it
    # every update of λ shows in the samples taken after it
    for update in model.lambda_history:
        later = [s["lambda"] for s in samples if s["timesteps"] >= update["timesteps"]]
        assert later and later[0] == pytest.approx(update["lambda"])
