"""Safety-Gymnasium's step API for safe-exo envs, and back; which keys ``Monitor`` can log.

Safety-Gymnasium and OmniSafe step an env as ``obs, reward, cost, terminated, truncated, info =
env.step(action)`` (a 6-tuple); Gymnasium (and ``SafeExo-v0``) return the 5-tuple and report
the cost in ``info["cost"]``. Safety-Gymnasium itself pins gymnasium 0.28 and does not support
Python 3.11, so it cannot be installed beside this package; these two wrappers follow its
documented conversion wrappers (``safety_gymnasium.wrappers.Gymnasium2SafetyGymnasium`` and
``SafetyGymnasium2Gymnasium``), so Gymnasium wrappers can sit between them::

    import gymnasium as gym
    import safe_exo_env
    from agents.training.safety_gym import Gymnasium2SafetyGymnasium, SafetyGymnasium2Gymnasium

    safe = Gymnasium2SafetyGymnasium(gym.make("SafeExo-v0"))
    obs, info = safe.reset(seed=0)
    obs, reward, cost, terminated, truncated, info = safe.step(safe.action_space.sample())
    plain = SafetyGymnasium2Gymnasium(safe)  # the 5-tuple again, cost in info["cost"]

**Monitor keys.** ``stable_baselines3.common.monitor.Monitor(env, info_keywords=keys)`` copies
``info[key]`` of an episode's last step into ``info["episode"]`` (and its CSV). ``SafeExo-v0``
reports running episode totals every step, so ``keys = ("episode_cost",
"episode_violating_steps")`` logs the episode's cost and violating steps. The shield's counters
are nested in ``info["shield"]``, which ``Monitor`` cannot reach; wrap the env in
:class:`agents.training.callbacks.EpisodeSafetyStats` first and use
:data:`agents.training.callbacks.EPISODE_KEYS` (``ep_cost``, ``ep_violating_steps``,
``ep_interventions``, ``ep_task_return``), as training does.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

from agents.training import metrics

#: Top-level info keys of ``SafeExo-v0`` that ``Monitor(info_keywords=...)`` can log.
MONITOR_KEYS = ("episode_cost", "episode_violating_steps")


class Gymnasium2SafetyGymnasium(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Step with Safety-Gymnasium's 6-tuple ``(obs, reward, cost, terminated, truncated,
    info)``; ``cost`` is ``info["cost"]`` (0 if absent), which stays in ``info``.

    :param env: a Gymnasium env reporting ``info["cost"]``.
    """

    def __init__(self, env: gym.Env) -> None:
        # Recorded so that ``gym.make(env.spec)`` rebuilds the wrapper stack.
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """Step the env.

        :param action: passed on unchanged.
        :return: ``(obs, reward, cost, terminated, truncated, info)``.
        """
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, metrics.step_cost(info), terminated, truncated, info


class SafetyGymnasium2Gymnasium(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Step with Gymnasium's 5-tuple from an env that returns Safety-Gymnasium's 6-tuple; the
    cost goes to ``info["cost"]``.

    :param env: an env whose ``step`` returns ``(obs, reward, cost, terminated, truncated,
        info)``.
    """

    def __init__(self, env: gym.Env) -> None:
        # Recorded so that ``gym.make(env.spec)`` rebuilds the wrapper stack.
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env.

        :param action: passed on unchanged.
        :return: ``(obs, reward, terminated, truncated, info)`` with ``info["cost"]``.
        """
        obs, reward, cost, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["cost"] = float(cost)
        return obs, reward, terminated, truncated, info
