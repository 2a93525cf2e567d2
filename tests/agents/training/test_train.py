"""One run: wrappers, the safety callback, determinism, checkpoints and the results schema.

Runs are tiny (a few hundred steps, 64-step episodes). Where a test needs violations it
shrinks the force limit (``y_max=0.05``), under which random actions break it often; the
shield is only used with the default env, whose certificate it carries.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor

import safe_exo_env  # noqa: F401
from agents.errors import AgentInputError
from agents.training.callbacks import EPISODE_KEYS, CostPenalty, EpisodeSafetyStats
from agents.training.config import load_hyperparams, make_run_config, parse_policy_kwargs
from agents.training.envs import make_env
from agents.training.train import RunTask, execute_task, train_model
from shields import BarrierShield

TINY = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}
TIGHT = {"y_max": 0.05}  # random actions violate |y| <= y_max often


def tiny(arm: str, seed: int = 0, **kw):
    kw.setdefault("timesteps", 256)
    kw.setdefault("n_envs", 2)
    kw.setdefault("eval_episodes", 2)
    kw.setdefault("max_episode_steps", 64)
    return make_run_config(arm, seed, overrides=TINY, **kw)


def _random_actions(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal(0.0, 1.0, (n, 1)), -1.0, 1.0).astype(np.float32)


def test_cost_penalty_subtracts_lambda_cost_and_keeps_task_reward() -> None:
    plain = gym.make("SafeExo-v0", **TIGHT)
    penalised = CostPenalty(gym.make("SafeExo-v0", **TIGHT), penalty_lambda=3.0)
    plain.reset(seed=5)
    penalised.reset(seed=5)
    costs = []
    for action in _random_actions(200):
        _, r, *_, info = plain.step(action)
        _, rp, *_, info_p = penalised.step(action)
        assert info_p["cost"] == info["cost"]
        assert rp == pytest.approx(r - 3.0 * info["cost"])
        assert info_p["task_reward"] == pytest.approx(r)
        costs.append(info["cost"])
    assert sum(c > 0 for c in costs) > 0  # the check above covered violating steps
    with pytest.raises(AgentInputError, match="penalty_lambda"):
        CostPenalty(gym.make("SafeExo-v0"), penalty_lambda=-1.0)


def test_episode_stats_agree_with_env_counters_and_monitor() -> None:
    env = Monitor(
        EpisodeSafetyStats(
            CostPenalty(gym.make("SafeExo-v0", max_episode_steps=300, **TIGHT), 2.0)
        ),
        info_keywords=EPISODE_KEYS,
    )
    env.reset(seed=1)
    task_rewards, done, info = [], False, {}
    for action in _random_actions(300, seed=1):
        _, _, terminated, truncated, info = env.step(action)
        task_rewards.append(info["task_reward"])
        done = terminated or truncated
    assert done
    episode = info["episode"]
    # the env keeps its own counters: an independent oracle for the wrapper's totals
    assert episode["ep_cost"] == pytest.approx(info["episode_cost"])
    assert episode["ep_violating_steps"] == info["episode_violating_steps"] > 0
    assert episode["ep_task_return"] == pytest.approx(sum(task_rewards))
    # Monitor's return is the penalised one the agent saw: task return - λ·cost
    assert episode["r"] == pytest.approx(sum(task_rewards) - 2.0 * info["episode_cost"], abs=1e-5)
    assert episode["ep_interventions"] == 0


def test_shield_sits_inside_every_sb3_wrapper() -> None:
    config = tiny("shielded")
    env = make_env(config, shielded=True, training=True)
    assert isinstance(env, Monitor)
    assert isinstance(env.env, EpisodeSafetyStats)
    assert isinstance(env.env.env, BarrierShield)
    assert isinstance(make_env(config, shielded=True, training=False), BarrierShield)
    penalty = make_env(tiny("penalty"), shielded=False, training=True)
    assert isinstance(penalty.env.env, CostPenalty)


def test_callback_totals_equal_per_episode_sums_and_history_is_cumulative() -> None:
    # 64-step rollouts of 64-step episodes: every step belongs to a finished episode, so the
    # per-step sums (callback) must equal the per-episode sums (wrapper + Monitor).
    config = tiny("unshielded", env_kwargs=TIGHT)
    _, train, wall = train_model(RunTask(config))
    assert wall > 0
    assert train["timesteps"] == 256
    assert train["episodes"] == 4
    assert train["violating_steps_total"] > 0
    assert train["cost_total"] == pytest.approx(sum(train["episode_costs"]))
    assert train["violating_steps_total"] == sum(train["episode_violating_steps"])
    assert train["violations_by_constraint"]["force"] > 0
    assert sum(train["violations_by_constraint"].values()) == pytest.approx(train["cost_total"])
    assert train["cost_rate"] == pytest.approx(train["cost_total"] * 1000 / 256)
    expected_failures = sum(v > 0 for v in train["episode_violating_steps"]) / 4
    assert train["failure_rate"] == pytest.approx(expected_failures)
    history = train["history"]
    assert [h["timesteps"] for h in history] == [128, 256]
    assert [h["episodes"] for h in history] == [2, 4]
    assert history[-1]["cumulative_cost"] == pytest.approx(train["cost_total"])
    assert history[0]["cumulative_cost"] == pytest.approx(sum(train["episode_costs"][:2]))
    assert history[0]["mean_episode_return"] == pytest.approx(np.mean(train["episode_returns"][:2]))
    assert train["interventions_total"] == 0 and train["intervention_rate"] == 0.0


def test_run_is_deterministic_given_its_seed() -> None:
    config = tiny("penalty", seed=3, env_kwargs=TIGHT, timesteps=128)
    a = execute_task(RunTask(config)).result
    b = execute_task(RunTask(config)).result
    other = execute_task(RunTask(tiny("penalty", seed=4, env_kwargs=TIGHT, timesteps=128))).result
    for result in (a, b, other):
        result.pop("timing")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["train"]["episode_returns"] != other["train"]["episode_returns"]
    # evaluation reports the task reward, not the penalised one
    per_episode = a["eval"]["per_episode"]
    assert all(e["task_return"] >= -4.01 * e["length"] for e in per_episode)
    assert a["train"]["cost_total"] > 0


def test_unshielded_run_result_schema_and_deployment_evaluation(tmp_path: Path) -> None:
    config = tiny("unshielded", eval_episodes=3)
    task = RunTask(
        config,
        checkpoint_dir=str(tmp_path / "ckpt"),
        checkpoint_freq=128,
        tensorboard_dir=str(tmp_path / "tb"),
    )
    output = execute_task(task)
    r = output.result
    assert r["arm"] == "unshielded" and r["seed"] == 0 and r["name"] == "unshielded-seed0"
    assert r["config_hash"] == config.config_hash() and len(r["config_hash"]) == 16
    assert set(r["timing"]) == {
        "train_wall_s",
        "train_steps_per_s",
        "eval_wall_s",
        "eval_curve_wall_s",
    }
    for key in ("eval", "eval_deployed_shielded"):
        ev = r[key]
        assert ev["seeds"] == [10_000, 10_001, 10_002]
        assert ev["episodes"] == 3 and len(ev["per_episode"]) == 3
        assert ev["steps"] == 3 * 64
        assert ev["cost_total"] == pytest.approx(sum(e["cost"] for e in ev["per_episode"]))
        assert isinstance(ev["failure_rate"], float) and math.isfinite(ev["tracking_rmse_mean"])
    assert r["eval"]["shielded"] is False and r["eval_deployed_shielded"]["shielded"] is True
    assert r["eval"]["interventions_total"] == 0
    json.dumps(r, allow_nan=False)  # the result is plain JSON
    # checkpoints every 128 steps (taken after an update, with the resume state) load as PPO
    # models; the final model is the one after the last update, so it acts differently
    names = sorted(p.name for p in (tmp_path / "ckpt").glob("model_*.zip"))
    assert names == ["model_128_steps.zip"]  # no rollout starts after the last one, at 256
    assert (tmp_path / "ckpt" / "resume-128.pkl").stat().st_size > 0
    final = tmp_path / "final.zip"
    final.write_bytes(output.model_zip)
    obs = np.full((1, 6), 0.3, dtype=np.float32)
    acts = [
        PPO.load(path, device="cpu").predict(obs, deterministic=True)[0]
        for path in (tmp_path / "ckpt" / names[0], final)
    ]
    assert len({a.tobytes() for a in acts}) == 2
    tb_runs = list((tmp_path / "tb").iterdir())
    assert len(tb_runs) == 1 and any(p.name.startswith("events.") for p in tb_runs[0].iterdir())


def test_safety_scalars_reach_tensorboard(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    config = tiny("unshielded", env_kwargs=TIGHT)
    _, train, _ = train_model(RunTask(config, tensorboard_dir=str(tmp_path)))
    (run_dir,) = list(tmp_path.iterdir())
    acc = EventAccumulator(str(run_dir))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"safety/rollout_cost", "safety/cumulative_violating_steps"} <= tags
    cumulative = acc.Scalars("safety/cumulative_violating_steps")
    assert [e.value for e in cumulative] == [
        h["cumulative_violating_steps"] for h in train["history"]
    ]


def test_hyperparams_file_and_policy_kwargs_parsing(tmp_path: Path) -> None:
    import torch.nn as nn

    block = load_hyperparams()
    assert block["policy"] == "MlpPolicy" and isinstance(block["policy_kwargs"], str)
    config = make_run_config("unshielded", 0)
    # the run takes the file's counts (whatever they are) as ints, and leaves them out of PPO's
    assert (config.timesteps, config.n_envs) == (int(block["n_timesteps"]), block["n_envs"])
    assert "n_envs" not in config.hyperparams and "n_timesteps" not in config.hyperparams
    assert "lagrangian" not in config.hyperparams  # not a PPO argument
    assert config.hyperparams["policy_kwargs"] == {"net_arch": {"pi": [64, 64], "vf": [64, 64]}}
    parsed = parse_policy_kwargs("dict(net_arch=[32, 32], activation_fn=nn.Tanh, ortho_init=False)")
    assert parsed == {"net_arch": [32, 32], "activation_fn": nn.Tanh, "ortho_init": False}
    with pytest.raises(AgentInputError, match="unsupported expression"):
        parse_policy_kwargs("dict(x=__import__('os').getcwd())")
    bad = tmp_path / "bad.yml"
    bad.write_text("SafeExo-v0:\n  n_steps: 64\n  n_stepz: 3\n")
    with pytest.raises(AgentInputError, match=r"unknown keys \['n_stepz'\]"):
        load_hyperparams(bad)
    with pytest.raises(AgentInputError, match="has no block 'Other-v0'"):
        load_hyperparams(bad, env_id="Other-v0")


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"arm": "sheilded", "seed": 0}, "arm must be one of"),
        ({"arm": "shielded", "seed": -1}, "seed must be an int >= 0"),
        ({"arm": "shielded", "seed": 0, "timesteps": 0}, "timesteps must be >= 1"),
        ({"arm": "penalty", "seed": 0, "penalty_lambda": math.nan}, "penalty_lambda"),
    ],
)
def test_bad_run_config_raises(kwargs: dict, fragment: str) -> None:
    with pytest.raises(AgentInputError, match=fragment):
        make_run_config(**kwargs)


def test_config_hash_tracks_what_changes_results(monkeypatch) -> None:
    import agents.identity

    base = tiny("unshielded")
    assert base.config_hash() == tiny("unshielded").config_hash()
    assert base.config_hash() != tiny("unshielded", seed=1).config_hash()
    assert base.config_hash() != tiny("unshielded", timesteps=512).config_hash()
    # λ only matters to the penalty arm
    assert tiny("shielded", penalty_lambda=1.0).config_hash() == tiny("shielded").config_hash()
    assert tiny("penalty", penalty_lambda=1.0).config_hash() != tiny("penalty").config_hash()
    # results of another results version are stale too
    before = base.config_hash()
    monkeypatch.setattr(agents.identity, "RESULTS_VERSION", agents.identity.RESULTS_VERSION + 1)
    assert base.config_hash() != before


def test_train_command_writes_result_and_model(tmp_path: Path, capsys) -> None:
    from agents.training.train import add_train_parser

    parser = argparse.ArgumentParser()
    add_train_parser(parser.add_subparsers())
    argv = ["train", "--arm", "penalty", "--timesteps", "64", "--n-envs", "1"]
    argv += ["--eval-episodes", "1", "--out", str(tmp_path), "--no-progress"]
    args = parser.parse_args([*argv, "--checkpoint-freq", "0"])
    assert args.handler(args) == 0
    run_dir = tmp_path / "penalty-seed0"
    result = json.loads((run_dir / "result.json").read_text())
    assert result["arm"] == "penalty" and result["config"]["penalty_lambda"] == 10.0
    # one whole rollout of the YAML's n_steps on one env
    assert result["train"]["timesteps"] == load_hyperparams()["n_steps"]
    assert (run_dir / "final.zip").stat().st_size > 0
    assert "results:" in capsys.readouterr().out


def test_train_command_never_redoes_or_overwrites_a_run(tmp_path: Path, monkeypatch) -> None:
    """Started again, a finished run is not retrained; other options into the same folder are
    refused before any work, naming them, and leave it unchanged; --force keeps it aside."""
    import agents.training.train
    from agents.training.train import add_train_parser

    parser = argparse.ArgumentParser()
    add_train_parser(parser.add_subparsers())
    argv = ["train", "--arm", "penalty", "--n-envs", "1", "--eval-episodes", "1"]
    argv += ["--out", str(tmp_path), "--no-progress", "--checkpoint-freq", "0"]
    args = parser.parse_args([*argv, "--timesteps", "64"])
    assert args.handler(args) == 0
    run_dir = tmp_path / "penalty-seed0"
    before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}

    def never(task):
        raise AssertionError(f"{task.config.name} was trained again")

    monkeypatch.setattr(agents.training.train, "execute_task", never)
    assert args.handler(args) == 0  # finished: reported, not run again
    with pytest.raises(AgentInputError, match=r"other settings: run\.timesteps: 64 -> 128"):
        args = parser.parse_args([*argv, "--timesteps", "128"])
        args.handler(args)
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before
    monkeypatch.undo()
    args = parser.parse_args([*argv, "--timesteps", "128", "--force"])
    assert args.handler(args) == 0
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("penalty-seed0.old-")]
    assert len(kept) == 1
    assert {
        run_dir / p.relative_to(kept[0]): p.read_bytes() for p in kept[0].rglob("*") if p.is_file()
    } == before
    assert json.loads((run_dir / "result.json").read_text())["config"]["timesteps"] == 128


def test_yaml_env_and_shield_options_reach_the_arms_they_belong_to(tmp_path: Path) -> None:
    path = tmp_path / "ppo.yml"
    path.write_text(
        "SafeExo-v0:\n  n_envs: 2\n  n_steps: 64\n"
        "  env_kwargs: {history: 2}\n"
        "  shield_kwargs: {observe_shield: [B_hat, mode], correction_penalty: 0.1}\n"
    )
    shielded = make_run_config("shielded", 0, hyperparams_path=path)
    unshielded = make_run_config("unshielded", 0, hyperparams_path=path)
    assert shielded.env_kwargs == unshielded.env_kwargs == {"history": 2}  # every arm's
    assert shielded.shield_kwargs["correction_penalty"] == 0.1
    # the shielded arm's options, which the unshielded arm's deployment uses; no other arm's
    assert unshielded.shield_kwargs == shielded.shield_kwargs
    assert make_run_config("penalty", 0, hyperparams_path=path).shield_kwargs == {}
    assert "env_kwargs" not in shielded.hyperparams and "shield_kwargs" not in shielded.hyperparams
    explicit = make_run_config("shielded", 0, hyperparams_path=path, shield_kwargs={})
    assert explicit.shield_kwargs == {}
    # the shielded arm trains and is evaluated on the longer observation
    env = make_env(shielded, shielded=True, training=False)
    plain = gym.make("SafeExo-v0", history=2)
    assert env.observation_space.shape[0] == plain.observation_space.shape[0] + 2
    # a policy trained unshielded is deployed under the shield as it was trained
    deployed = make_run_config("unshielded", 0, shield_kwargs=shielded.shield_kwargs)
    env = make_env(deployed, shielded=True, training=False)
    assert env.observation_space == gym.make("SafeExo-v0").observation_space


def test_a_typo_in_the_shield_options_is_refused_before_training(tmp_path: Path) -> None:
    path = tmp_path / "ppo.yml"
    path.write_text("SafeExo-v0:\n  n_steps: 64\n  shield_kwargs: {observe: [B_hat]}\n")
    with pytest.raises(AgentInputError, match=r"unknown BarrierShield keywords \['observe'\]"):
        make_run_config("shielded", 0, hyperparams_path=path)
    path.write_text("SafeExo-v0:\n  n_steps: 64\n  env_kwargs: [1, 2]\n")
    with pytest.raises(AgentInputError, match="env_kwargs must be a mapping"):
        make_run_config("shielded", 0, hyperparams_path=path)


def test_ctrl_c_on_train_is_one_line_and_130_and_the_rerun_resumes_saying_from_where(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import functools

    import yaml
    from stable_baselines3.common.callbacks import BaseCallback

    import agents.training.train
    from agents.cli import main
    from agents.training.config import DEFAULT_HYPERPARAMS

    class Interrupt(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps > 200:  # after the checkpoints at 64, 128 and 192
                raise KeyboardInterrupt
            return True

    blocks = yaml.safe_load(DEFAULT_HYPERPARAMS.read_text())
    for block in blocks.values():
        block.update(n_steps=32, batch_size=32, n_epochs=1)
    hyperparams = tmp_path / "tiny.yml"
    hyperparams.write_text(yaml.safe_dump(blocks))
    argv = ["train", "--timesteps", "384", "--n-envs", "2", "--eval-episodes", "1"]
    argv += ["--checkpoint-freq", "64", "--hyperparams", str(hyperparams), "--no-progress"]
    argv += ["--out", str(tmp_path / "out")]
    original = agents.training.train.train_model
    interrupted = functools.partial(original, extra_callbacks=[Interrupt(0)])
    monkeypatch.setattr(agents.training.train, "train_model", interrupted)
    assert main(argv) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "safe-exo train: interrupted; the run resumes from its last checkpoint: run the same "
        "command again"
    ]
    monkeypatch.setattr(agents.training.train, "train_model", original)
    assert main(argv) == 0
    checkpoint = tmp_path / "out" / "shielded-seed0" / "checkpoints" / "resume-192.pkl"
    assert capsys.readouterr().err.splitlines()[0] == (
        f"shielded-seed0: resuming from its checkpoint at step 192 of 384 ({checkpoint})"
    )
    result = json.loads((tmp_path / "out" / "shielded-seed0" / "result.json").read_text())
    assert result["train"]["resumed_from"] == 192
