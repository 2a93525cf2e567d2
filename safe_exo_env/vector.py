"""Native numpy vector env of ``SafeExo-v0``: one batched step for ``num_envs`` episodes.

A thin shell over the functional core (:mod:`safe_exo_env.functional`,
:mod:`safe_exo_env.dynamics`) holding the batch's state as arrays with a leading env axis; the
single env :class:`~safe_exo_env.env.SafeExoEnv` runs the same functions on Python floats. It
gives the numbers of ``num_envs`` single envs (through ``gymnasium.make``) seeded
``seed, seed + 1, ...``: each sub-env owns its random generator and draws its episodes exactly
as the single env does. Autoreset follows Gymnasium's default ``NEXT_STEP`` mode: the step after
an episode ends resets that sub-env, ignores its action, and returns its first observation with
reward 0 and the reset ``info`` values. ``infos`` is a dict of arrays with the single env's keys
(every key for every sub-env, so no ``_key`` masks).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from safe_exo_env import dynamics, schedules
from safe_exo_env import functional as F
from safe_exo_env.config import ExoConfig, control_interface, parse_reset_options
from safe_exo_env.errors import EnvConfigError, InvalidActionError, InvalidResetOptionError
from safe_exo_env.ops import ARRAY
from shields.interface import ControlInterface


class SafeExoVectorEnv(VectorEnv):
    """``num_envs`` copies of ``SafeExo-v0`` stepped as one batch (see the module docstring).

    :param num_envs: number of sub-envs.
    :param max_episode_steps: truncation horizon (``gymnasium.make_vec`` passes the spec's
        1000); ``None`` never truncates.
    :param render_mode: ``None`` or ``"rgb_array"`` (a tuple of frames).
    :param kwargs: the single env's parameters (:class:`~safe_exo_env.config.ExoConfig`).
    :raises EnvConfigError: for ``num_envs`` or ``max_episode_steps`` out of range, an
        unknown ``render_mode`` or an unknown env argument.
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
        **kwargs: Any,
    ) -> None:
        if not (isinstance(num_envs, int | np.integer) and num_envs >= 1):
            raise EnvConfigError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if max_episode_steps is not None and not (
            isinstance(max_episode_steps, int | np.integer) and max_episode_steps >= 1
        ):
            raise EnvConfigError(
                f"max_episode_steps must be None or an int >= 1, got {max_episode_steps!r}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise EnvConfigError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        try:
            self.cfg = ExoConfig(**kwargs)
        except TypeError as exc:
            raise EnvConfigError(f"unknown SafeExo-v0 argument: {exc}") from None
        n = int(num_envs)
        self.num_envs = n
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.dt = self.cfg.dt
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.single_observation_space = self.cfg.observation_space()
        self.observation_space = batch_space(self.single_observation_space, n)
        cfg = self.cfg
        m = 2 * (cfg.substeps + 1)
        self._index = np.arange(n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._signals: list[Any] = [None] * n
        # The functional core's state, one entry per sub-env.
        self._x1, self._x2, self._u = np.zeros(n), np.zeros(n), np.zeros(n)
        # Coefficient tuples (unpacking a tuple is free, an array's rows are views to build).
        self._phi = tuple(np.zeros(n) for _ in range(6))
        self._clears = (np.zeros(n), np.zeros(n))
        self._clear = (0.0, 0.0)  # the lowest of each, for the whole batch
        self._near = True
        self._rows = np.zeros((3, m, n))
        self._kh = np.full(n, cfg.kh_range[0])
        # A schedule's levels, their maps (built once) and each sub-env's place in it.
        self._maps = None if cfg.kh_schedule is None else schedules.level_maps(cfg)
        self._level = np.zeros(n, dtype=np.int64)
        self._target = np.zeros(n, dtype=np.int64)
        self._key = np.zeros(n, dtype=np.uint64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._obs = np.zeros((n, cfg.obs_dim), dtype=np.float32)
        self._ep_cost = np.zeros(n)
        self._ep_viol = np.zeros(n, dtype=np.int64)
        self._done = np.zeros(n, dtype=bool)
        self._clock = 0
        self._synced = True
        horizon = min(max_episode_steps or F.TABLE_STEPS, F.TABLE_STEPS)
        self._table = np.zeros((n, int(horizon) + 1, 1 + len(cfg.preview_steps)))
        self._started = False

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

    def _reset_envs(
        self, idx: np.ndarray, kh_opt: np.ndarray | None, x0: np.ndarray | None
    ) -> None:
        """Start new episodes in sub-envs ``idx``, drawing from their own generators.

        :param idx: the sub-envs.
        :param kh_opt: their stiffnesses from the reset options, or ``None``.
        :param x0: their initial states ``(len(idx), 2)``, or ``None`` (at rest).
        """
        cfg = self.cfg
        kh, signals, keys = F.draw_episodes([self._rngs[i] for i in idx], cfg, kh_opt)
        kh, level, phi, clear, rows = schedules.episode_maps(kh, cfg, self._maps)
        if level is not None:
            self._level[idx], self._target[idx], self._key[idx] = level, level, keys
        # Arrays handed out in an earlier info are never written: copy before editing.
        self._kh = self._kh.copy()
        self._kh[idx] = kh
        for i, sig in zip(idx, signals, strict=True):
            self._signals[i] = sig
        if len(idx) == self.num_envs:  # written in place: no table-sized temporary
            F.reference_rows(signals, cfg, 0, self._table.shape[1], out=self._table)
        else:
            self._table[idx] = F.reference_rows(signals, cfg, 0, self._table.shape[1])
        for mine, new in zip((*self._phi, *self._clears), (*phi, *clear), strict=True):
            mine[idx] = new
        self._rows[:, :, idx] = rows
        self._x1[idx], self._x2[idx] = (0.0, 0.0) if x0 is None else (x0[:, 0], x0[:, 1])
        self._u[idx] = 0.0
        # The batch is settled against its lowest levels; the new states are measured next step.
        self._clear = (float(self._clears[0].min()), float(self._clears[1].min()))
        self._near = True
        self._steps[idx] = 0
        self._ep_cost, self._ep_viol = self._ep_cost.copy(), self._ep_viol.copy()
        self._ep_cost[idx] = 0.0
        self._ep_viol[idx] = 0
        self._obs[idx] = F.initial_observation(self._x1[idx], self._table[idx, 0], cfg, ARRAY)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every sub-env.

        :param seed: an int (sub-env ``i`` is seeded ``seed + i``), a list of ``num_envs`` seeds,
            or ``None`` (keep the generators; fresh ones at the first reset).
        :param options: ``{"kh": ..., "state": ...}``: a number or ``num_envs`` stiffnesses, a
            state of shape ``(2,)`` or ``(num_envs, 2)``.
        :return: the first observations and the reset ``infos``.
        """
        seeds = self._seeds(seed)
        super().reset(seed=int(seed) if isinstance(seed, int | np.integer) else None)
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(s)[0]
        kh, x0 = parse_reset_options(options, self.cfg, self.num_envs)
        # New state arrays: the previous infos handed the old ones out.
        self._x1, self._x2 = self._x1.copy(), self._x2.copy()
        self._reset_envs(self._index, kh, x0)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._clock = 0
        self._synced = True
        self._started = True
        info = F.reset_info(self._x1, self._x2, self._table[:, 0, 0], self._kh, self.cfg, ARRAY)
        return self._obs.copy(), info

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
        """One step of every sub-env: the functional core on arrays.

        :param actions: shape ``(num_envs, 1)`` (or ``(num_envs,)``).
        :return: observations, rewards, terminations, truncations, infos.
        :raises gymnasium.error.ResetNeeded: before the first :meth:`reset`.
        :raises InvalidActionError: on non-finite or malformed actions (no state is changed).
        """
        if not self._started:
            raise ResetNeeded("call reset() before step()")
        cfg, ops = self.cfg, ARRAY
        a = self._as_actions(actions)
        if self._maps is not None:
            self._advance_kh()
        a, saturated = F.saturate(a, ops)
        u = cfg.u_max * a
        x1, x2 = self._x1, self._x2
        n1, n2 = dynamics.transition(self._phi, x1, x2, u)
        force, rate, self._near = dynamics.violations(
            self._clear, self._rows, x1, x2, u, n1, n2, self._near, cfg, ops
        )
        self._x1, self._x2, self._u = n1, n2, u
        self._steps += 1
        done = self._done
        fresh = np.count_nonzero(done) > 0
        if fresh:  # NEXT_STEP autoreset: these sub-envs start over and ignore their actions
            idx = np.flatnonzero(done)
            self._synced &= len(idx) == self.num_envs
            keep = ~done
            force, rate, saturated = force & keep, rate & keep, saturated & keep
            self._reset_envs(idx, None, None)
        self._clock += 1  # steps since reset(): no sub-env's episode is longer
        if self._clock >= self._table.shape[1] and self._steps.max() >= self._table.shape[1]:
            ext = F.reference_rows(
                self._signals, cfg, self._table.shape[1], 2 * self._table.shape[1]
            )
            self._table = np.concatenate([self._table, ext], axis=1)
        if self._synced:  # every episode at the same step: a view, not a gather
            row = self._table[:, int(self._steps[0])]
        else:
            row = self._table[self._index, self._steps]
        ref = row[:, 0]
        F.observe(self._obs, n1, a, row, cfg, ops)
        r = F.reward(n1, ref, a, cfg, ops)
        if fresh:
            self._obs[idx] = F.initial_observation(n1[idx], row[idx], cfg, ops)
            r[idx] = 0.0
        c = F.cost(force, rate, saturated)
        self._ep_cost, self._ep_viol = F.tally(self._ep_cost, self._ep_viol, c, ops)
        terminated = F.terminal(c, cfg, ops)
        truncated = F.truncated(self._steps, self.max_episode_steps)
        self._done = terminated | truncated
        info = F.step_info(
            c, force, rate, saturated, self._ep_cost, self._ep_viol, n1, n2, ref, self._kh, cfg, ops
        )
        return self._obs.copy(), r, terminated, truncated, info

    def _advance_kh(self) -> None:
        """Every sub-env's scheduled stiffness for the coming step (:func:`schedules.advance`);
        the maps are gathered only when some level changes."""
        maps = self._maps
        level, self._target = schedules.advance(
            self.cfg.kh_schedule,  # type: ignore[arg-type]
            self._key,
            self._steps,
            self._level,
            self._target,
            len(maps.levels),  # type: ignore[union-attr]
        )
        if np.count_nonzero(level != self._level):
            kh, phi, rows = maps.at(level)  # type: ignore[union-attr]
            self._phi, self._rows, self._kh = tuple(phi), rows, kh  # new arrays
        self._level = level

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` frame per sub-env (see :meth:`SafeExoEnv.render`)."""
        if self.render_mode is None:
            return None
        from safe_exo_env.render import render_frame

        y_max = self.cfg.y_max
        refs = self._table[self._index, np.minimum(self._steps, self._table.shape[1] - 1), 0]
        return tuple(
            render_frame(
                float(self._x1[i]),
                float(refs[i]) * y_max,
                float(self._u[i]),
                float(self._kh[i]),
                self.cfg,
            )
            for i in range(self.num_envs)
        )
