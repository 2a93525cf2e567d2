"""A Gymnasium vector env as a stable-baselines3 ``VecEnv``: :class:`SB3VecEnv`.

stable-baselines3 accepts only its own ``VecEnv`` (``DummyVecEnv``, ``SubprocVecEnv``, ...);
handed a ``gymnasium.vector.VectorEnv`` it fails with an error about OpenAI Gym. Wrap it::

    import gymnasium as gym
    import safe_exo_env  # registers SafeExo-v0
    from shields import VectorBarrierShield
    from stable_baselines3 import PPO
    from agents import SB3VecEnv

    venv = SB3VecEnv(VectorBarrierShield(gym.make_vec("SafeExo-v0", num_envs=8)))
    model = PPO("MlpPolicy", venv).learn(10_000)

The adapter keeps SB3's conventions, so SB3's wrappers (``VecMonitor``, ``VecNormalize``) and
callbacks work unchanged:

- **Autoreset.** SB3 resets a finished env within the same ``step``: the returned observation
  is the new episode's first, the last one is ``infos[i]["terminal_observation"]``, and
  ``infos[i]["TimeLimit.truncated"]`` tells a time limit from a termination. Gymnasium's vector
  envs may do the same (``SAME_STEP``), let the caller reset (``DISABLED``: the adapter calls
  ``reset(options={"reset_mask": done})``), or reset one step late (``NEXT_STEP``, the default,
  and ``SafeExo-v0``'s native vector env). In ``NEXT_STEP`` mode the adapter takes the reset
  step itself, at once, when *every* sub-env has finished (the usual case of envs reset together
  and ended by the same time limit); a finished subset cannot be reset alone in that mode, so
  the adapter then raises :class:`~agents.errors.AgentInputError` asking for ``SAME_STEP`` or
  ``DISABLED`` mode (``gymnasium.vector.SyncVectorEnv(..., autoreset_mode=...)``).
- **Seeding.** ``seed(s)`` then ``reset()`` seeds sub-env ``i`` with ``s + i``, as
  ``DummyVecEnv`` does; ``set_options`` passes one options dict to the vector env's reset (all
  sub-envs must get the same dict). ``reset_infos[i]`` is the info of sub-env ``i``'s last
  reset, autoresets included.
- **Infos.** A Gymnasium vector env's dict of arrays (nested dicts, such as
  ``info["shield"]``, included) becomes one dict per sub-env with Python scalars; keys masked
  out by Gymnasium's ``_key`` arrays are left out of that sub-env's dict.
- **Rewards** are ``float32`` and dones are ``terminated | truncated``, as in ``DummyVecEnv``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from agents.errors import AgentInputError


def _mode(venv: VectorEnv) -> AutoresetMode:
    mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    return mode if isinstance(mode, AutoresetMode) else AutoresetMode(str(mode))


def split_infos(info: Mapping[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """One info dict per sub-env from a Gymnasium vector env's dict of arrays.

    Nested dicts are split recursively; a key ``k`` with a mask ``_k`` appears only in the
    dicts of the sub-envs the mask marks; 1-D numeric arrays become Python scalars.

    :param info: the vector env's info (arrays with a leading axis of ``num_envs``).
    :param num_envs: the number of sub-envs.
    :return: ``num_envs`` dicts.
    :raises IndexError: when a value has fewer than ``num_envs`` entries.
    """
    # This runs on every training step, for every key of every nested dict: the checks are
    # ordered so that the common case (a numeric array, no mask) costs least. The ndarray test
    # comes first because isinstance(x, Mapping) goes through the ABC machinery, some four
    # times dearer, and nearly every value is an array.
    out: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        items: Sequence[Any]
        if isinstance(value, np.ndarray):
            # one call for the whole column: Python floats/bools/ints
            items = value.tolist() if value.ndim == 1 and value.dtype != object else value
        elif isinstance(value, Mapping):
            items = split_infos(value, num_envs)
        else:
            items = value
        mask = info.get("_" + key)
        if mask is None:
            # extra entries are ignored, as indexing them did; too few would end zip early
            if len(items) < num_envs:
                raise IndexError(f"info[{key!r}] has {len(items)} entries for {num_envs} sub-envs")
            for part, item in zip(out, items, strict=False):
                part[key] = item
        else:
            for i in np.flatnonzero(mask).tolist():
                out[i][key] = items[i]
    return out


class SB3VecEnv(VecEnv):
    """A Gymnasium ``VectorEnv`` as a stable-baselines3 ``VecEnv`` (see the module docstring).

    :param venv: the vector env, in any autoreset mode (``metadata["autoreset_mode"]``; the
        default is Gymnasium's ``NEXT_STEP``).
    :raises AgentInputError: if ``venv`` is not a Gymnasium vector env.
    """

    def __init__(self, venv: VectorEnv) -> None:
        if not isinstance(venv, VectorEnv):
            raise AgentInputError(
                f"SB3VecEnv needs a gymnasium.vector.VectorEnv, got {type(venv).__name__}"
            )
        self.venv = venv
        self.autoreset_mode = _mode(venv)
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    # -- reset / step -----------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        """Reset every sub-env (with the seeds of :meth:`seed` and options of ``set_options``,
        used once).

        :return: the first observations.
        :raises AgentInputError: if the sub-envs were given different options.
        """
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] or None
        if any(o != self._options[0] for o in self._options):
            raise AgentInputError(
                "SB3VecEnv.set_options: a Gymnasium vector env takes one options dict for all "
                f"sub-envs, got different ones: {self._options!r}"
            )
        obs, info = self.venv.reset(seed=seeds, options=dict(options) if options else None)
        self.reset_infos = split_infos(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions of the next :meth:`step_wait`.

        :param actions: one action per sub-env.
        """
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every sub-env; finished ones are reset within this step (SB3's convention).

        :return: ``(obs, rewards, dones, infos)``.
        """
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        done = np.logical_or(terminated, truncated)
        n = self.num_envs
        if self.autoreset_mode is AutoresetMode.SAME_STEP and "final_obs" in info:
            infos = split_infos(info, n)
            finals = split_infos(info.get("final_info", {}), n)
            final_obs = info["final_obs"]
            for i in np.flatnonzero(done):
                self.reset_infos[i] = {
                    k: v for k, v in infos[i].items() if k not in ("final_obs", "final_info")
                }
                infos[i] = {
                    **self.reset_infos[i],
                    **finals[i],
                    "terminal_observation": final_obs[i],
                }
        else:
            infos = split_infos(info, n)
        time_limit = np.logical_and(truncated, np.logical_not(terminated)).tolist()
        for item, limit in zip(infos, time_limit, strict=True):
            item["TimeLimit.truncated"] = limit
        if done.any() and self.autoreset_mode is not AutoresetMode.SAME_STEP:
            last = np.array(obs, copy=True)
            obs = self._reset_finished(done, obs)
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = last[i]
        return obs, np.asarray(reward, dtype=np.float32), done, infos

    def _reset_finished(self, done: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Start new episodes in the finished sub-envs now; return the updated observations."""
        if self.autoreset_mode is AutoresetMode.DISABLED:
            new_obs, info = self.venv.reset(options={"reset_mask": done.copy()})
            parts = split_infos(info, self.num_envs)
            for i in np.flatnonzero(done):
                self.reset_infos[i] = parts[i]
            obs = np.array(obs, copy=True)
            obs[done] = new_obs[done]
            return obs
        if not done.all():
            raise AgentInputError(
                "SB3VecEnv: sub-envs "
                f"{np.flatnonzero(done).tolist()} of {self.num_envs} finished while the others "
                "run on, and a NEXT_STEP-autoreset vector env cannot reset a subset within the "
                "step; use a vector env in SAME_STEP or DISABLED autoreset mode (e.g. "
                "gymnasium.vector.SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP))"
            )
        # NEXT_STEP: the next step resets every sub-env and ignores its action; take it now.
        actions = np.zeros(self.venv.action_space.shape, dtype=self.venv.action_space.dtype)
        new_obs, _, _, _, info = self.venv.step(actions)
        self.reset_infos = split_infos(info, self.num_envs)
        return new_obs

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    # -- attributes --------------------------------------------------------------------------
    def _lookup(self, name: str) -> Any:
        env: Any = self.venv
        while True:
            if name in vars(env) or hasattr(type(env), name):
                return getattr(env, name)
            inner = getattr(env, "env", None)
            if inner is None or inner is env:
                return getattr(env, name)
            env = inner

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute (sub-envs share it), once per index.

        :param attr_name: the attribute, looked up through the vector wrappers.
        :param indices: the sub-envs (None: all).
        :return: the value, repeated per index.
        """
        if attr_name == "render_mode":
            value = getattr(self.venv, "render_mode", None)
        else:
            value = self._lookup(attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector env (all sub-envs share it).

        :param attr_name: the attribute.
        :param value: its new value.
        :param indices: must cover every sub-env.
        :raises AgentInputError: always for one sub-env (``indices``): a vector env's
            attributes are shared.
        """
        if len(list(self._get_indices(indices))) != self.num_envs:
            raise AgentInputError("SB3VecEnv.set_attr: a vector env's attributes are shared")
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        """Call a method of the vector env once and return its result per index.

        :param method_name: the method.
        :param method_args: its positional arguments.
        :param indices: the sub-envs (None: all).
        :param kwargs: its keyword arguments.
        :return: the result, repeated per index.
        """
        result = self._lookup(method_name)(*method_args, **kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """Whether the vector env is wrapped by ``wrapper_class`` (a single-env wrapper never is).

        :param wrapper_class: the wrapper class.
        :param indices: the sub-envs (None: all).
        :return: one bool per index.
        """
        env: Any = self.venv
        found = False
        while env is not None:
            found = found or isinstance(env, wrapper_class)
            inner = getattr(env, "env", None)
            env = None if inner is env else inner
        return [found for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """The sub-envs' frames (``render_mode="rgb_array"``).

        :return: one frame per sub-env.
        """
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs
