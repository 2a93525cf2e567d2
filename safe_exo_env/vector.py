"""Native numpy vector env of ``SafeExo-v0``: one batched step for ``num_envs`` episodes.

A shell that holds the batch's state (:class:`safe_exo_env.functional.ExoState`, arrays with a
leading env axis) and does the autoreset; the step and reset are those of
:mod:`safe_exo_env.functional`, which the single env :class:`~safe_exo_env.env.SafeExoEnv` runs
on Python floats. It gives the numbers of ``num_envs`` single envs (through ``gymnasium.make``)
seeded ``seed, seed + 1, ...``: each sub-env owns its random generator and draws its episodes
exactly as the single env does. ``infos`` is a dict of arrays with the single env's keys, every
key for every sub-env (no ``_key`` masks) except where noted below.

The three autoreset modes of Gymnasium's ``VectorEnv`` (``autoreset_mode=``, also in
``metadata["autoreset_mode"]``), with the layout of ``gymnasium.vector.SyncVectorEnv``:

* ``NEXT_STEP`` (default): the step after an episode ends resets that sub-env, ignores its
  action, and returns its first observation with reward 0 and the reset ``info`` values.
* ``SAME_STEP``: a sub-env whose episode ends is reset within that step; the step returns the new
  episode's first observation and reset ``info`` values, the last observation in
  ``info["final_obs"]`` (an object array, ``None`` elsewhere) and the last step's info in
  ``info["final_info"]``, each with its mask (``_final_obs``, ``_final_info``, and ``_key`` for
  every key inside ``final_info``).
* ``DISABLED``: nothing is reset by ``step``; the caller resets finished sub-envs with
  ``reset(options={"reset_mask": mask})``. Stepping a finished sub-env raises ``ResetNeeded``.

``reset(options={"reset_mask": mask})`` (a bool array of shape ``(num_envs,)``) resets only the
marked sub-envs, in every mode, as ``SyncVectorEnv`` does: the others keep their observation,
and the top-level ``info`` keys carry ``_key`` masks marking the reset sub-envs.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from safe_exo_env import functional as F
from safe_exo_env import task
from safe_exo_env.config import (
    ExoConfig,
    check_render_mode,
    control_interface,
    parse_reset_options,
)
from safe_exo_env.errors import EnvConfigError, InvalidActionError, InvalidResetOptionError
from safe_exo_env.task import TABLE_STEPS
from shields.interface import ControlInterface


def _autoreset_mode(value: object) -> AutoresetMode:
    try:
        return value if isinstance(value, AutoresetMode) else AutoresetMode(value)
    except ValueError:
        raise EnvConfigError(
            f"autoreset_mode must be one of {[m.value for m in AutoresetMode]} (or the "
            f"AutoresetMode members), got {value!r}"
        ) from None


def _spliced(info: dict[str, Any], part: dict[str, Any], idx: np.ndarray) -> dict[str, Any]:
    """``info`` with the entries ``idx`` of every array replaced by ``part``'s (new arrays)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _spliced(value, part[key], idx)
        else:
            new = np.array(value, copy=True)
            new[idx] = part[key]
            out[key] = new
    return out


def _marked(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``info`` with a ``_key`` mask beside every key, nested dicts included (Gymnasium's
    layout for values present in some sub-envs only)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        out[key] = _marked(value, mask) if isinstance(value, dict) else value
        out["_" + key] = mask.copy()
    return out


class SafeExoVectorEnv(VectorEnv):
    """``num_envs`` copies of ``SafeExo-v0`` stepped as one batch (see the module docstring).

    :param num_envs: number of sub-envs.
    :param max_episode_steps: truncation horizon (``gymnasium.make_vec`` passes the spec's
        1000); ``None`` never truncates.
    :param render_mode: ``None`` or ``"rgb_array"`` (a tuple of frames).
    :param autoreset_mode: ``NEXT_STEP`` (default), ``SAME_STEP`` or ``DISABLED``
        (a ``gymnasium.vector.AutoresetMode`` or its value).
    :param kwargs: the single env's parameters, fields of
        :class:`~safe_exo_env.config.ExoConfig` (taken as :class:`SafeExoEnv` takes them).
    :raises EnvConfigError: when ``num_envs`` is not an int ≥ 1, the autoreset mode is not one
        of the three, or a keyword is not a field of ``ExoConfig``.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": 50,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int | None = 1000,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **kwargs: Any,
    ) -> None:
        if not (isinstance(num_envs, int | np.integer) and num_envs >= 1):
            raise EnvConfigError(f"num_envs must be an int >= 1, got {num_envs!r}")
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.params = F.EnvParams(ExoConfig.from_kwargs(kwargs), max_episode_steps)
        self.cfg = self.params.cfg
        n = int(num_envs)
        self.num_envs = n
        self.max_episode_steps = self.params.limit
        self.dt = self.cfg.dt
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.single_observation_space = self.cfg.observation_space()
        self.observation_space = batch_space(self.single_observation_space, n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._state: F.ExoState | None = None
        self._done = np.zeros(n, dtype=bool)
        self._width = min(self.max_episode_steps or TABLE_STEPS, TABLE_STEPS) + 1

    def shield_interface(self) -> ControlInterface:
        """What a shield may assume, identical for every sub-env."""
        return control_interface(self.cfg)

    # -- reset ----------------------------------------------------------------------------------
    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise InvalidResetOptionError(
                f"seed must be None, an int, or a list of num_envs = {self.num_envs} seeds, "
                f"got {len(seeds)} seeds"
            )
        return seeds

    def _reset_mask(self, mask: Any) -> np.ndarray:
        n = self.num_envs
        if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,)):
            raise InvalidResetOptionError(
                f"options['reset_mask'] must be a numpy bool array of shape ({n},), got {mask!r}"
            )
        if not mask.any():
            raise InvalidResetOptionError(
                f"options['reset_mask'] must mark at least one sub-env, got {mask!r}"
            )
        return mask.copy()

    def _fresh(self, idx: np.ndarray, kh: np.ndarray | None, x0: np.ndarray | None) -> F.ExoState:
        """New episodes for sub-envs ``idx``, drawn from their own generators."""
        state = self._state
        width = self._width if state is None else state.table.shape[1]
        rngs = [self._rngs[i] for i in idx.tolist()]
        return F.initial(rngs, self.params, kh, x0, width)  # type: ignore[arg-type]

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every sub-env, or in those of ``options["reset_mask"]``.

        :param seed: an int (sub-env ``i`` is seeded ``seed + i``), a list of ``num_envs`` seeds,
            or ``None`` (keep the generators; fresh ones at the first reset).
        :param options: ``{"kh": ..., "state": ..., "reset_mask": ...}``: a number or
            ``num_envs`` stiffnesses, a state of shape ``(2,)`` or ``(num_envs, 2)``, and the
            bool mask of the sub-envs to reset (default: all).
        :return: the first observations and the reset ``infos``.
        :raises ResetNeeded: when a ``reset_mask`` is given before the first full reset.
        """
        options = None if options is None else dict(options)
        mask = None
        if options is not None and "reset_mask" in options:
            mask = self._reset_mask(options.pop("reset_mask"))
            if self._state is None:
                raise ResetNeeded("call reset() without a reset_mask first")
        seeds = self._seeds(seed)
        kh, x0 = parse_reset_options(options or None, self.cfg, self.num_envs)
        super().reset(seed=int(seed) if isinstance(seed, int | np.integer) else None)
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        for i in idx.tolist():
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        if mask is None:
            self._state = self._fresh(idx, kh, x0)
            self._done = np.zeros(self.num_envs, dtype=bool)
            return self._state.obs.copy(), F.reset_info(self._state, self.params)
        fresh = self._fresh(idx, None if kh is None else kh[idx], None if x0 is None else x0[idx])
        self._state = F.restart(self._state, idx, fresh)  # type: ignore[arg-type]
        self._done = self._done & ~mask
        return self._state.obs.copy(), _marked(F.reset_info(self._state, self.params), mask)

    def _as_actions(self, actions: Any) -> np.ndarray:
        n = self.num_envs
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidActionError(
                f"actions must be a finite array of shape ({n}, 1), got {actions!r}"
            ) from None
        if a.shape != (n, 1) and a.shape != (n,):
            raise InvalidActionError(f"actions must have shape ({n}, 1), got shape {a.shape}")
        return a.reshape(n)

    # -- step -------------------------------------------------------------------------------------
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One step of every sub-env (:func:`safe_exo_env.functional.step` on arrays), with
        the autoreset of ``autoreset_mode``.

        :param actions: shape ``(num_envs, 1)`` (or ``(num_envs,)``).
        :return: observations, rewards, terminations, truncations, infos.
        :raises gymnasium.error.ResetNeeded: before the first :meth:`reset`, and in ``DISABLED``
            mode for a finished sub-env that was not reset.
        :raises InvalidActionError: on non-finite or malformed actions (no state is changed).
        """
        state = self._state
        if state is None:
            raise ResetNeeded("call reset() before step()")
        a = self._as_actions(actions)
        mode, params, pending = self.autoreset_mode, self.params, self._done
        if mode is AutoresetMode.NEXT_STEP and np.count_nonzero(pending):
            obs, r, terminated, truncated, info = self._reset_step(state, a, pending)
        else:
            if mode is AutoresetMode.DISABLED and np.count_nonzero(pending):
                raise ResetNeeded(
                    f"sub-envs {np.flatnonzero(pending).tolist()} finished their episodes: "
                    "reset them with reset(options={'reset_mask': mask}) before the next step"
                )
            state, r, terminated, truncated, info = F.step(state, a, params)
            self._state = state
            obs = state.obs.copy()
        done = terminated | truncated
        if mode is AutoresetMode.SAME_STEP and np.count_nonzero(done):
            info = self._same_step_reset(done, obs, info)
            obs = self._state.obs.copy()
            done = np.zeros(self.num_envs, dtype=bool)
        self._done = done
        return obs, r, terminated, truncated, info

    def _reset_step(self, state: F.ExoState, a: np.ndarray, pending: np.ndarray) -> tuple:
        """The ``NEXT_STEP`` step that starts the episodes of ``pending`` and steps the others.

        The new episodes go in before the transition too, so that the batch's step does not
        read past the finished episodes' reference table; their action is then ignored.
        """
        task.check_finite(a)  # before any draw: a refused step changes nothing
        idx = np.flatnonzero(pending)
        fresh = self._fresh(idx, None, None)
        state, r, events = F.transition(F.restart(state, idx, fresh), a, self.params)
        state = F.restart(state, idx, fresh)
        r[idx] = 0.0
        terminated, truncated, info = F.outcome(state, F.masked(events, ~pending), self.params)
        self._state = state
        return state.obs.copy(), r, terminated, truncated, info

    def _same_step_reset(
        self, done: np.ndarray, final_obs: np.ndarray, info: dict[str, Any]
    ) -> dict[str, Any]:
        """Start new episodes in the sub-envs of ``done`` now; the ``info`` of the step in
        ``SyncVectorEnv``'s ``SAME_STEP`` layout."""
        idx = np.flatnonzero(done)
        fresh = self._fresh(idx, None, None)
        self._state = F.restart(self._state, idx, fresh)  # type: ignore[arg-type]
        out = _spliced(info, F.reset_info(fresh, self.params), idx)
        finals = np.full(self.num_envs, None, dtype=object)
        for i in idx.tolist():
            finals[i] = final_obs[i]
        out["final_obs"], out["_final_obs"] = finals, done.copy()
        out["final_info"], out["_final_info"] = _marked(info, done), done.copy()
        return out

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` frame per sub-env (see :meth:`SafeExoEnv.render`)."""
        if self.render_mode is None:
            return None
        from safe_exo_env.render import render_frame

        cfg, s = self.cfg, self._state
        if s is None:
            return tuple(render_frame(0.0, 0.0, 0.0, cfg.kh_range[0], cfg) for _ in self._rngs)
        return tuple(
            render_frame(
                float(s.x1[i]),
                float(s.ref[i]) * cfg.y_max,
                float(s.u[i]),
                float(s.kh[i]),
                cfg,
            )
            for i in range(self.num_envs)
        )
