"""SB3 ``VecEnv`` wrappers of a training env: the cost penalty and per-episode safety totals.

They are the batched twins of :class:`agents.training.callbacks.CostPenalty` and
:class:`agents.training.callbacks.EpisodeSafetyStats` (the single-env wrappers of the
``DummyVecEnv``
path, kept for the training benchmark), with the same info keys, so the callbacks and
``VecMonitor(info_keywords=EPISODE_KEYS)`` read one schema on either path. Stack (innermost
first): :class:`agents.SB3VecEnv` -> :class:`VecCostPenalty` (penalty and penalty_pid arms) ->
:class:`VecEpisodeSafetyStats` -> :class:`SafetyVecMonitor` (SB3's ``VecMonitor``).
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from agents.errors import AgentInputError
from agents.training import metrics


class PicklableVecEnvWrapper(VecEnvWrapper):
    """A ``VecEnvWrapper`` that pickles (SB3's keeps a ``mappingproxy`` of its class), so a
    training env stack can go into a resumable checkpoint (:mod:`agents.training.resume`)."""

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.pop("class_attributes", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.class_attributes = dict(inspect.getmembers(self.__class__))


class SafetyVecMonitor(PicklableVecEnvWrapper, VecMonitor):
    """SB3's ``VecMonitor``, picklable (see :class:`PicklableVecEnvWrapper`)."""


class VecCostPenalty(PicklableVecEnvWrapper):
    """Reward ``r - λ·cost`` per sub-env; ``info["task_reward"]`` keeps ``r``.

    ``penalty_lambda`` may be changed between steps (the Lagrangian arm's callback does).

    :param venv: the SB3 vector env (its infos carry ``cost``).
    :param penalty_lambda: λ >= 0.
    :raises AgentInputError: if ``penalty_lambda`` is not a finite float >= 0.
    """

    def __init__(self, venv: VecEnv, penalty_lambda: float) -> None:
        super().__init__(venv)
        if not math.isfinite(penalty_lambda) or penalty_lambda < 0:
            raise AgentInputError(
                f"penalty_lambda must be a finite float >= 0, got {penalty_lambda!r}"
            )
        self.penalty_lambda = float(penalty_lambda)

    def reset(self) -> VecEnvObs:
        """Reset the vector env.

        :return: the first observations.
        """
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        """Step; rewards become ``r - λ·cost``.

        :return: ``(obs, rewards, dones, infos)``.
        """
        obs, rewards, dones, infos = self.venv.step_wait()
        # tolist: the Python floats that float(rewards[i]) gives, in one call for all envs
        for info, reward in zip(infos, np.asarray(rewards).tolist(), strict=True):
            info["task_reward"] = metrics.task_reward(reward, info)
        costs = np.array([metrics.step_cost(info) for info in infos], dtype=float)
        penalised = (rewards - self.penalty_lambda * costs).astype(np.float32)
        return obs, penalised, dones, infos


class VecEpisodeSafetyStats(PicklableVecEnvWrapper):
    """Per sub-env episode totals of cost, violating steps, interventions and task return, put
    in the info of the episode's last step under :data:`agents.training.callbacks.EPISODE_KEYS`.

    :param venv: the SB3 vector env (below any cost penalty's reward, which it undoes through
        ``info["task_reward"]``).
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        n = self.num_envs
        self._cost = np.zeros(n)
        self._violating = np.zeros(n, dtype=np.int64)
        self._interventions = np.zeros(n, dtype=np.int64)
        self._task_return = np.zeros(n)

    def reset(self) -> VecEnvObs:
        """Reset the vector env and the totals.

        :return: the first observations.
        """
        for arr in (self._cost, self._violating, self._interventions, self._task_return):
            arr[:] = 0
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        """Step and add to the totals; a finished episode's last info carries them.

        :return: ``(obs, rewards, dones, infos)``.
        """
        obs, rewards, dones, infos = self.venv.step_wait()
        # The per-env rules stay those of agents.training.metrics; only the totals are added as
        # arrays,
        # element by element as before, instead of one numpy item access per env and total.
        cost = np.array([metrics.step_cost(info) for info in infos], dtype=float)
        overridden = [metrics.step_overridden(info) for info in infos]
        task = [
            metrics.task_reward(reward, info)
            for info, reward in zip(infos, np.asarray(rewards).tolist(), strict=True)
        ]
        self._cost += cost
        self._violating += cost > 0.0
        self._interventions += np.array(overridden, dtype=np.int64)
        self._task_return += np.array(task, dtype=float)
        finished = np.flatnonzero(dones)
        if finished.size:
            for i in finished.tolist():
                info = infos[i]
                info["ep_cost"] = float(self._cost[i])
                info["ep_violating_steps"] = int(self._violating[i])
                info["ep_interventions"] = int(self._interventions[i])
                info["ep_task_return"] = float(self._task_return[i])
            for arr in (self._cost, self._violating, self._interventions, self._task_return):
                arr[finished] = 0
        return obs, rewards, dones, infos


def find_wrapper(venv: Any, cls: type) -> Any:
    """The first wrapper of class ``cls`` in an SB3 ``VecEnvWrapper`` chain (None if absent).

    :param venv: the outermost vector env.
    :param cls: the wrapper class.
    :return: the wrapper or None.
    """
    while venv is not None:
        if isinstance(venv, cls):
            return venv
        venv = getattr(venv, "venv", None)
    return None
