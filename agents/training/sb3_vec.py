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
  envs may do the same (``SAME_STEP``: the adapter reads ``final_obs`` and ``final_info``), let
  the caller reset (``DISABLED``), or reset one step late (``NEXT_STEP``, the default). In the
  last two modes the adapter resets the finished sub-envs at once with
  ``reset(options={"reset_mask": done})``, which ``SyncVectorEnv``, ``AsyncVectorEnv``,
  ``SafeExo-v0``'s native vector env and ``VectorBarrierShield`` accept (in ``NEXT_STEP`` mode
  it clears their pending autoreset); when every sub-env of a ``NEXT_STEP`` env has finished
  (envs reset together and ended by the same time limit) it takes the autoreset step instead.
- **Seeding and options.** ``seed(s)`` then ``reset()`` seeds sub-env ``i`` with ``s + i``, as
  ``DummyVecEnv`` does. ``set_options`` passes one options dict to the vector env's reset: a
  Gymnasium vector env takes one dict for all sub-envs, so different dicts are refused at the
  call (:class:`~agents.errors.AgentInputError`) and the options set before are kept.
  ``reset_infos[i]`` is the info of sub-env ``i``'s last reset, autoresets included.
- **Per-index calls.** ``get_attr`` returns the vector env's attribute once per index. Over a
  ``SyncVectorEnv`` (found through vector wrappers) ``set_attr``, and ``env_method`` of a method
  its sub-envs have, act on the sub-envs of ``indices``, as ``DummyVecEnv``'s do. Otherwise
  (the native env, its wrappers) an attribute or method belongs to the whole batch:
  ``env_method("render", indices=...)`` returns the frames of those sub-envs, and ``set_attr``
  or another ``env_method`` on a subset of the sub-envs is refused at the call
  (:class:`~agents.errors.AgentInputError`), changing nothing.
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
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from agents.errors import AgentInputError
from shields.report import INFO_KEYS, info_dict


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
            items = _shield_rows(value, num_envs) or split_infos(value, num_envs)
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


def _shield_rows(report: Mapping[str, Any], num_envs: int) -> list[dict[str, Any]] | None:
    """A vector shield's ``info["shield"]`` split per env by :func:`shields.report.info_dict`
    (the schema's dict display, about half the cost of building each dict key by key): the
    same dicts as :func:`split_infos` gives; None when ``report`` is not such a report (then
    :func:`split_infos` splits it)."""
    if tuple(report) != INFO_KEYS:
        return None
    shape, columns = (num_envs,), []
    for value in report.values():
        if value.__class__ is not np.ndarray or value.shape != shape or value.dtype.hasobject:
            return None
        columns.append(value.tolist())
    return list(map(info_dict, zip(*columns, strict=True)))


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
        obs, info = self.venv.reset(seed=seeds, options=dict(options) if options else None)
        self.reset_infos = split_infos(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options of the next :meth:`reset`: one dict for every sub-env.

        :param options: a dict, or one dict per sub-env (all equal).
        :raises AgentInputError: on different dicts (the options set before are kept).
        """
        if isinstance(options, Sequence) and any(o != options[0] for o in options):
            raise AgentInputError(
                "SB3VecEnv.set_options: a Gymnasium vector env takes one options dict for all "
                f"sub-envs, got different ones: {list(options)!r}; nothing was set"
            )
        super().set_options(options)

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
        if self.autoreset_mode is AutoresetMode.NEXT_STEP and done.all():
            # The next step resets every sub-env and ignores its action; take it now.
            actions = np.zeros(self.venv.action_space.shape, dtype=self.venv.action_space.dtype)
            new_obs, _, _, _, info = self.venv.step(actions)
            self.reset_infos = split_infos(info, self.num_envs)
            return new_obs
        new_obs, info = self.venv.reset(options={"reset_mask": done.copy()})
        parts = split_infos(info, self.num_envs)
        for i in np.flatnonzero(done):
            self.reset_infos[i] = parts[i]
        obs = np.array(obs, copy=True)
        obs[done] = new_obs[done]
        return obs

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

    def _sub_envs(self, name: str | None = None) -> list[gym.Env] | None:
        """The sub-env objects of a ``SyncVectorEnv`` under vector wrappers, when they have
        ``name`` (else ``None``: the name belongs to the batch)."""
        env: Any = self.venv
        while env is not None:
            if isinstance(env, SyncVectorEnv):
                subs = list(env.envs)
                return subs if name is None or all(e.has_wrapper_attr(name) for e in subs) else None
            inner = getattr(env, "env", None)
            env = None if inner is env else inner
        return None

    def _subset(self, call: str, indices: VecEnvIndices) -> list[int]:
        """The indices, refused when they are a strict subset and the batch is shared."""
        idx = list(self._get_indices(indices))
        if sorted(set(idx)) != list(range(self.num_envs)):
            raise AgentInputError(
                f"SB3VecEnv.{call}: {type(self.venv).__name__} has no sub-env objects, so it "
                f"cannot act on sub-envs {idx} alone (of {self.num_envs}); call it for every "
                "sub-env (indices=None). Nothing was changed"
            )
        return idx

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute (sub-envs share it), once per index.

        :param attr_name: the attribute, looked up through the vector wrappers.
        :param indices: the sub-envs (None: all).
        :return: one value per index.
        """
        idx = list(self._get_indices(indices))
        if attr_name == "render_mode":
            value = getattr(self.venv, "render_mode", None)
        else:
            value = self._lookup(attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of each sub-env of ``indices`` (of the batch, when it is shared).

        :param attr_name: the attribute.
        :param value: its new value.
        :param indices: the sub-envs (None: all).
        :raises AgentInputError: for a subset of a shared batch (nothing is set).
        """
        subs = self._sub_envs()
        if subs is not None:
            for i in self._get_indices(indices):
                subs[i].set_wrapper_attr(attr_name, value)
            return
        self._subset("set_attr", indices)
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        """Call a method of each sub-env of ``indices`` (a shared batch's method once).

        :param method_name: the method.
        :param method_args: its positional arguments.
        :param indices: the sub-envs (None: all).
        :param kwargs: its keyword arguments.
        :return: one result per index (``"render"`` of a batch: each sub-env's frame).
        :raises AgentInputError: for another method on a subset of a shared batch (nothing is
            called).
        """
        subs = self._sub_envs(method_name)
        if subs is not None:
            return [
                subs[i].get_wrapper_attr(method_name)(*method_args, **kwargs)
                for i in self._get_indices(indices)
            ]
        if method_name == "render":
            frames = self.venv.render()
            idx = list(self._get_indices(indices))
            return [None if frames is None else frames[i] for i in idx]
        idx = self._subset("env_method", indices)
        result = self._lookup(method_name)(*method_args, **kwargs)
        return [result for _ in idx]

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
