"""PPO arguments from a run's hyperparameters (agents/training/ppo_kwargs.py): rl-zoo's ``lin_``
schedules."""

from __future__ import annotations

import pickle

import gymnasium as gym
import pytest
from hypothesis import given
from hypothesis import strategies as st
from stable_baselines3 import PPO

from agents.errors import AgentInputError
from agents.training.ppo_kwargs import ppo_arguments


@given(
    initial=st.floats(1e-6, 1.0),
    progress=st.floats(0.0, 1.0),
)
def test_a_linear_schedule_scales_with_the_progress_remaining(initial: float, progress: float):
    policy, kwargs = ppo_arguments(
        {"policy": "MlpPolicy", "learning_rate": f"lin_{initial!r}", "gamma": 0.98}
    )
    assert policy == "MlpPolicy" and kwargs["gamma"] == 0.98
    schedule = kwargs["learning_rate"]
    assert schedule(progress) == initial * progress
    assert pickle.loads(pickle.dumps(schedule))(progress) == schedule(progress)


def test_sb3_reads_the_schedule() -> None:
    policy, kwargs = ppo_arguments(
        {"policy": "MlpPolicy", "learning_rate": "lin_1e-3", "clip_range": 0.2, "n_steps": 64}
    )
    model = PPO(policy, gym.make("Pendulum-v1"), device="cpu", **kwargs)
    assert model.lr_schedule(1.0) == pytest.approx(1e-3)
    assert model.lr_schedule(0.25) == pytest.approx(2.5e-4)
    assert model.clip_range(0.5) == pytest.approx(0.2)


def test_a_number_passes_unchanged() -> None:
    _, kwargs = ppo_arguments({"policy": "MlpPolicy", "learning_rate": 3e-4})
    assert kwargs["learning_rate"] == 3e-4
    assert ppo_arguments({"policy": "MlpPolicy"})[1] == {}


@pytest.mark.parametrize("text", ["lin_abc", "exp_1e-3", "lin_-1", "lin_nan", "lin_0", "1e-3"])
def test_a_malformed_schedule_is_refused(text: str) -> None:
    with pytest.raises(AgentInputError, match=r"learning_rate: expected a number or 'lin_<value>'"):
        ppo_arguments({"policy": "MlpPolicy", "learning_rate": text})
