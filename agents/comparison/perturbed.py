"""``SafeExo-v0``'s vector env with a human or a sensor outside what the env declares, for the
robustness table (:mod:`agents.comparison.robustness`): measurement outside the guarantee.

:class:`PerturbedExoVectorEnv` simulates the true plant of its keywords (say ``kh = 3``, with
``kh_range = (3, 12)`` so that the env accepts it) and may add Gaussian noise to the observed
force ``y``, while its ``shield_interface()`` declares the env of the same keywords without
the perturbation: the shipped stiffness interval ``[4, 12]`` and its certificate, and an exact
``y``. A shield built on it therefore certifies the human it was told about, and the table
shows what happens to the one it meets. Nothing else changes: the reward, ``info["cost"]``
and ``info["tracking_error"]`` are those of the true plant and the true force.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.errors import AgentInputError
from safe_exo_env.config import ExoConfig, control_interface
from safe_exo_env.vector import SafeExoVectorEnv
from shields.interface import ControlInterface

#: The keywords of the true plant that the declaration leaves out (it keeps the shipped ones).
UNDECLARED = ("kh_range", "kh")


class PerturbedExoVectorEnv(SafeExoVectorEnv):
    """The native vector env of the true plant, declaring the unperturbed one (see the module
    docstring).

    :param num_envs: sub-envs.
    :param y_noise: the standard deviation of the noise added to the observed ``y / y_max``
        (a fraction of the force limit), >= 0; drawn from a generator per sub-env seeded with
        its episode's seed, so an episode's noise does not depend on the batch.
    :param max_episode_steps: truncation horizon.
    :param kwargs: the true plant's :class:`~safe_exo_env.config.ExoConfig` fields.
    :raises AgentInputError: for a negative or non-finite ``y_noise``.
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        y_noise: float = 0.0,
        max_episode_steps: int | None = 1000,
        **kwargs: Any,
    ) -> None:
        if not (math.isfinite(y_noise) and y_noise >= 0.0):
            raise AgentInputError(f"y_noise must be a finite float >= 0, got {y_noise!r}")
        super().__init__(num_envs, max_episode_steps=max_episode_steps, **kwargs)
        declared = {k: v for k, v in kwargs.items() if k not in UNDECLARED}
        self.declared_cfg = ExoConfig.from_kwargs(declared)
        self.y_noise = float(y_noise)
        self._noise_rngs = [np.random.default_rng() for _ in range(self.num_envs)]

    def shield_interface(self) -> ControlInterface:
        """What the env declares: the interface of the unperturbed plant."""
        return control_interface(self.declared_cfg)

    def _noisy(self, obs: np.ndarray) -> np.ndarray:
        if self.y_noise > 0.0:
            noise = np.array([rng.normal() for rng in self._noise_rngs]) * self.y_noise
            bound = self.cfg.obs_y_bound
            obs[:, 0] = np.clip(obs[:, 0] + noise, -bound, bound)
        return obs

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """:meth:`SafeExoVectorEnv.reset`; a seeded reset also seeds each sub-env's noise.

        :param seed: as the vector env takes it.
        :param options: as the vector env takes them.
        :return: the first (noisy) observations and the reset infos.
        """
        if seed is not None:
            for i, s in enumerate(self._seeds(seed)):
                if s is not None:
                    self._noise_rngs[i] = np.random.default_rng([int(s), 0x5E11])
        obs, info = super().reset(seed=seed, options=options)
        return self._noisy(obs), info

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """:meth:`SafeExoVectorEnv.step` of the true plant; the observed ``y`` gets its noise.

        :param actions: shape ``(num_envs, 1)`` (or ``(num_envs,)``).
        :return: observations, rewards, terminations, truncations, infos.
        """
        obs, reward, terminated, truncated, info = super().step(actions)
        return self._noisy(obs), reward, terminated, truncated, info
