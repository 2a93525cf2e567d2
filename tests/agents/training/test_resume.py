"""An interrupted run resumes from its last checkpoint and ends with the figures of a run that
was never interrupted: training figures, λ history and evaluation bit-identical."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from stable_baselines3.common.callbacks import BaseCallback

from agents.training.config import RunConfig, make_run_config
from agents.training.resume import checkpoint_path, latest_checkpoint, load_checkpoint
from agents.training.train import RunTask, execute_task, train_model

TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 2}
SESSION_KEYS = ("resumed_from", "steps_this_session")


class Interrupt(BaseCallback):
    """Raise KeyboardInterrupt (as Ctrl-C would) once training passes ``at`` steps."""

    def __init__(self, at: int) -> None:
        super().__init__(0)
        self.at = at

    def _on_step(self) -> bool:
        if self.num_timesteps > self.at:
            raise KeyboardInterrupt
        return True


def small(arm: str, timesteps: int) -> RunConfig:
    """A run of a few rollouts whose episodes end mid-rollout."""
    return make_run_config(
        arm,
        0,
        timesteps=timesteps,
        n_envs=2,
        eval_episodes=1,
        max_episode_steps=50,
        overrides=TINY,
    )


def _figures(result: dict) -> str:
    train = {k: v for k, v in result["train"].items() if k not in SESSION_KEYS}
    return json.dumps({"train": train, "eval": result["eval"]}, sort_keys=True)


@pytest.mark.parametrize("arm", ["penalty_pid", "shielded", "ppo_lag", "cppo_pid"])
def test_interrupted_run_resumes_from_its_checkpoint_bit_identically(arm, tmp_path: Path) -> None:
    config = make_run_config(
        arm,
        1,
        timesteps=384,
        n_envs=2,
        eval_episodes=2,
        max_episode_steps=50,  # episodes end mid-rollout: the checkpoint holds a live episode
        overrides=TINY,
        env_kwargs={"y_max": 0.05} if arm != "shielded" else None,
    )
    uninterrupted = execute_task(RunTask(config)).result
    task = RunTask(
        config,
        checkpoint_dir=str(tmp_path / "ckpt"),
        checkpoint_freq=128,
        tensorboard_dir=str(tmp_path / "tb"),
    )
    with pytest.raises(KeyboardInterrupt):
        train_model(task, extra_callbacks=[Interrupt(at=300)])
    path, state = latest_checkpoint(tmp_path / "ckpt", config.config_hash())
    assert path.name == "resume-256.pkl" and state["num_timesteps"] == 256
    resumed = execute_task(task).result
    assert resumed["train"]["resumed_from"] == 256
    assert resumed["train"]["steps_this_session"] == 384 - 256
    assert _figures(resumed) == _figures(uninterrupted)
    if arm == "penalty_pid":
        assert len(resumed["train"]["lagrangian"]["history"]) == 384 // 64
    if arm in ("ppo_lag", "cppo_pid"):
        # λ moves after each rollout (32 steps per env) in which the 50-step episodes of both
        # envs end: env step 50·k falls in rollout ceil(50·k / 32), of 64 env steps each
        history = resumed["train"]["lagrangian"]["history"]
        assert [h["timesteps"] for h in history] == [math.ceil(50 * k / 32) * 64 for k in (1, 2, 3)]
        assert [h["episodes"] for h in history] == [2, 2, 2]
        final = resumed["train"]["lagrangian"]["final_lambda"]
        assert math.isfinite(final) and final > 0  # d = 0, the default: no NaN, λ grows
    if arm != "shielded":
        assert resumed["train"]["cost_total"] > 0
    # one TensorBoard folder, continued
    assert [p.name for p in (tmp_path / "tb").iterdir()] == [f"{config.name}_1"]


def test_checkpoint_of_other_settings_is_ignored(tmp_path: Path) -> None:
    config = small("unshielded", 128)
    task = RunTask(config, checkpoint_dir=str(tmp_path), checkpoint_freq=64)
    execute_task(task)
    path = checkpoint_path(tmp_path, 64)
    assert load_checkpoint(path, config.config_hash()) is not None
    assert load_checkpoint(path, "another-hash") is None
    other = small("unshielded", 192)
    result = execute_task(RunTask(other, checkpoint_dir=str(tmp_path), checkpoint_freq=64)).result
    assert result["train"]["resumed_from"] == 0  # the checkpoint there was of other settings
    path.write_bytes(b"truncated")
    assert load_checkpoint(path, other.config_hash()) is None


def test_a_resumed_run_announces_and_takes_the_latest_valid_checkpoint(tmp_path: Path) -> None:
    config = small("shielded", 384)
    task = RunTask(config, checkpoint_dir=str(tmp_path), checkpoint_freq=64)
    with pytest.raises(KeyboardInterrupt):
        train_model(task, extra_callbacks=[Interrupt(at=200)])
    # checkpoints at the rollout starts 64, 128 and 192: the newest two resume files are kept,
    # and every model archive has the resume state of its step
    assert sorted(p.name for p in tmp_path.glob("resume-*.pkl")) == [
        "resume-128.pkl",
        "resume-192.pkl",
    ]
    assert sorted(p.name for p in tmp_path.glob("model_*.zip")) == [
        f"model_{n}_steps.zip" for n in (128, 192, 64)
    ]
    said: list[str] = []
    _, train, _ = train_model(task, log=said.append)
    assert train["resumed_from"] == 192
    assert said == [
        f"{config.name}: resuming from its checkpoint at step 192 of 384 "
        f"({checkpoint_path(tmp_path, 192)})"
    ]
    # a truncated newest file is passed over for the one before it
    checkpoint_path(tmp_path, 384).write_bytes(b"truncated")
    # (the resumed session took 256 and 320, and kept those two)
    path, state = latest_checkpoint(tmp_path, config.config_hash())
    assert path == checkpoint_path(tmp_path, 320) and state["num_timesteps"] == 320
