"""Native numpy vector env of ``SafeExo-v0``: one batched step for ``num_envs`` episodes.

It gives the same numbers as ``num_envs`` single envs (:class:`~safe_exo_env.env.SafeExoEnv`
through ``gymnasium.make``) seeded ``seed, seed + 1, ...``: each sub-env owns its random
generator and draws its episodes exactly as the single env does. Autoreset follows Gymnasium's
default ``NEXT_STEP`` mode: the step after an episode ends resets that sub-env, ignores its
action, and returns its first observation with reward 0 and the reset ``info`` values.
``infos`` is a dict of arrays with the single env's keys (every key for every sub-env, so no
``_key`` masks).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from safe_exo_env import core
from safe_exo_env.env import ERROR_CLIP
from safe_exo_env.errors import EnvConfigError, InvalidActionError, InvalidResetOptionError
from safe_exo_env.references import sample_many
from shields.interface import ControlInterface


class SafeExoVectorEnv(VectorEnv):
    """``num_envs`` copies of ``SafeExo-v0`` stepped as one batch (see the module docstring).

    :param num_envs: number of sub-envs.
    :param max_episode_steps: truncation horizon (``gymnasium.make_vec`` passes the spec's
        1000); ``None`` never truncates.
    :param render_mode: ``None`` or ``"rgb_array"`` (a tuple of frames).
    :param kwargs: the single env's parameters (:class:`~safe_exo_env.core.ExoConfig`).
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
            self.cfg = core.ExoConfig(**kwargs)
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
        m = self.cfg.substeps
        self._rows = np.arange(n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._signals: list[Any] = [None] * n
        # Batch on the last axis so that sub-sample maxima reduce over a middle axis (fast).
        self._Z = np.zeros((3, n))
        self._G = np.zeros((3, 2 * (m + 1) + 3, n))
        self._y_bound = self.cfg.obs_y_bound
        self._unit_y = self.cfg.y_max == 1.0
        self._ncols = 3 + len(self.cfg.preview_steps)
        self._neg_lam = -self.cfg.action_penalty
        self._m = self.cfg.substeps + 1  # sub-samples per step
        self._h = self.cfg.history
        self._terminate = self.cfg.terminate_on_violation
        self._shapes = ((n, 1), (n,))
        self._kh = np.zeros(n)
        self._steps = np.zeros(n, dtype=np.int64)
        self._obs = np.zeros((n, self.cfg.obs_dim), dtype=np.float32)
        self._ep_cost = np.zeros(n)
        self._ep_viol = np.zeros(n, dtype=np.int64)
        self._prev_done = np.zeros(n, dtype=bool)
        self._any_done = False
        self._k = 0
        horizon = min(max_episode_steps or core.TABLE_STEPS, core.TABLE_STEPS)
        self._table = np.zeros((n, int(horizon) + 1, 1 + len(self.cfg.preview_steps)))
        self._started = False

    def shield_interface(self) -> ControlInterface:
        """What a shield may assume, identical for every sub-env."""
        return core.control_interface(self.cfg)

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

    def _options(self, options: dict[str, Any] | None) -> tuple:
        if options is None:
            return None, None
        if not isinstance(options, dict) or not set(options) <= {"kh", "state"}:
            raise InvalidResetOptionError(
                f"options must be a dict with keys among ['kh', 'state'], got {options!r}"
            )
        n, kh, x0 = self.num_envs, None, None
        if "kh" in options:
            raw = np.asarray(options["kh"], dtype=object)
            if raw.ndim == 0:
                raw = np.full(n, options["kh"], dtype=object)
            if raw.shape != (n,):
                raise InvalidResetOptionError(
                    f"options['kh'] must be a number or an array of shape ({n},), "
                    f"got {options['kh']!r}"
                )
            kh = np.array(
                [
                    core.check_kh(v, self.cfg.kh_range, name=f"options['kh'][{i}]")
                    for i, v in enumerate(raw)
                ]
            )
        if "state" in options:
            s = np.asarray(options["state"], dtype=object)
            if s.shape == (2,):
                s = np.broadcast_to(s, (n, 2))
            if s.shape != (n, 2):
                raise InvalidResetOptionError(
                    f"options['state'] must have shape (2,) or ({n}, 2), got {options['state']!r}"
                )
            x0 = np.stack(
                [core.check_state(row, name=f"options['state'][{i}]") for i, row in enumerate(s)]
            )
        return kh, x0

    def _reset_envs(self, idx: np.ndarray, kh_opt: np.ndarray | None, x0: np.ndarray | None):
        """Start new episodes in sub-envs ``idx``, drawing from their own generators."""
        cfg = self.cfg
        n_rows = self._table.shape[1]
        # Arrays handed out in an earlier info are never written: copy before editing.
        kh_all = self._kh.copy()
        # Per sub-env the draws come in the single env's order: kh, then the reference.
        for j, i in enumerate(idx):
            kh = float(self._rngs[i].uniform(*cfg.kh_range))
            if kh_opt is not None:
                kh = float(kh_opt[j])
            elif cfg.kh is not None:
                kh = cfg.kh
            kh_all[i] = kh
        signals = sample_many(cfg.generator, [self._rngs[i] for i in idx])
        for i, sig in zip(idx, signals, strict=True):
            self._signals[i] = sig
        if len(idx) == self.num_envs:  # written in place: no table-sized temporary
            core.reference_rows(signals, cfg, 0, n_rows, out=self._table)
        else:
            self._table[idx] = core.reference_rows(signals, cfg, 0, n_rows)
        self._kh = kh_all
        G = core.step_matrices(kh_all[idx], cfg)
        G[:, :, 2] *= cfg.u_max  # the batch works on actions, u = ū a
        # Rows: ẏ/ẏ_max and y/y_max at the sub-samples (y(dt) last), the action itself (so one
        # max over |rows| checks everything, and y(dt), a sit side by side for the
        # observation), then x(dt).
        m = cfg.substeps + 1
        a_row = np.broadcast_to([0.0, 0.0, 1.0], (len(idx), 1, 3))
        G = np.concatenate([G[:, m : 2 * m], G[:, :m], a_row, G[:, 2 * m :]], axis=1)
        self._G[:, :, idx] = G.transpose(2, 1, 0)
        self._Z[:, idx] = 0.0
        if x0 is not None:
            self._Z[:2, idx] = x0.T
        # While all sub-envs are at the same step `_k` counts for all; else `_steps` does.
        if len(idx) == self.num_envs:
            self._k = 0
        else:
            if self._k >= 0:
                self._steps[:] = self._k
            self._k = -1
            self._steps[idx] = 0
        for name in ("_ep_cost", "_ep_viol"):
            arr = getattr(self, name).copy()
            arr[idx] = 0
            setattr(self, name, arr)
        self._obs[idx] = 0.0
        self._obs[idx, 0] = np.clip(self._Z[0, idx] / cfg.y_max, -self._y_bound, self._y_bound)
        self._obs[idx, 2 : 3 + len(cfg.preview_steps)] = self._table[idx, 0]

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seeds = self._seeds(seed)
        super().reset(seed=int(seed) if isinstance(seed, int | np.integer) else None)
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(s)[0]
        kh, x0 = self._options(options)
        self._reset_envs(self._rows, kh, x0)
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        self._any_done = False
        self._started = True
        n, y_max = self.num_envs, self.cfg.y_max
        y = self._Z[0].copy()
        ref = self._table[:, 0, 0] * y_max
        zeros = np.zeros(n)
        info = {
            "cost": zeros,
            "violations": {
                "force": np.zeros(n, dtype=bool),
                "force_rate": np.zeros(n, dtype=bool),
                "actuator": np.zeros(n, dtype=bool),
            },
            "episode_cost": zeros.copy(),
            "episode_violating_steps": np.zeros(n, dtype=np.int64),
            "y": y,
            "ref": ref,
            "tracking_error": y - ref,
            "privileged": {"x": self._Z[:2].T.copy(), "kh": self._kh},
        }
        return self._obs.copy(), info

    def _extend_tables(self) -> None:
        n_rows = self._table.shape[1]
        ext = core.reference_rows(self._signals, self.cfg, n_rows, 2 * n_rows)
        self._table = np.concatenate([self._table, ext], axis=1)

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

    def _check_finite(self, a: np.ndarray) -> None:
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            msg = (
                f"actions must be finite, got {a[bad].tolist()} at sub-envs {bad}; "
                "no state was changed"
            )
            self._Z[2] = 0.0  # the rejected actions must not linger (render() reads them)
            raise InvalidActionError(msg)

    # -- step: one fused numpy pass over the batch ----------------------------------------------
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        n, m = self.num_envs, self._m
        Z = self._Z
        a = Z[2]  # the actions are the third input of the batched map
        if type(actions) is np.ndarray and actions.size == n and actions.shape in self._shapes:
            a[:] = actions.reshape(n)
        else:
            a[:] = self._as_actions(actions)
        out = np.einsum("krn,kn->rn", self._G, Z)
        sub = np.abs(out[: 2 * m + 1])
        # Rows: |ẏ|/ẏ_max and |y|/y_max at every sub-sample, then |a|. Most steps break
        # nothing anywhere in the batch, and one reduction tells.
        smax = float(sub.max())
        flags = np.zeros((5, n), dtype=bool)
        sat, v_rate, v_force, terminated, truncated = flags
        any_sat = any_viol = False
        if smax > 1.0 or smax != smax:
            if not math.isfinite(smax):
                self._check_finite(a)
            np.greater(sub[2 * m], 1.0, out=sat)
            any_sat = bool(sat.any())
            if any_sat:  # the actuator cannot exceed ū: redo the step with saturated forces
                a = np.clip(a, -1.0, 1.0)
                Z[2] = a
                out = np.einsum("krn,kn->rn", self._G, Z)
                sub = np.abs(out[: 2 * m])
            viol = (sub[: 2 * m] > 1.0).reshape(2, m, n).any(axis=1, out=flags[1:3])
            any_viol = bool(viol.any())
        Z[:2] = out[2 * m + 1 :]
        x = out[2 * m + 1 :].T
        y = out[2 * m + 1]
        y_n = out[2 * m - 1]  # y(dt) / y_max
        k = self._k
        if k >= 0:
            k += 1
            self._k = k
        else:
            self._steps += 1
        fresh = self._any_done
        if fresh:
            idx = np.flatnonzero(self._prev_done)
            a = a.copy()
            a[idx] = 0.0
            sat[idx] = False
            if any_viol:
                viol[:, idx] = False
            self._reset_envs(idx, None, None)
            k = self._k
            x = Z[:2].T.copy()
            y = Z[0].copy()
            y_n = y / self.cfg.y_max
        table = self._table
        if k >= 0:
            if k >= table.shape[1]:
                self._extend_tables()
                table = self._table
            rows = table[:, k]
        else:
            if self._steps.max() >= table.shape[1]:
                self._extend_tables()
                table = self._table
            rows = table[self._rows, self._steps]
        h = self._h
        if h:
            obs = self._obs
            sy = self._ncols
            obs[:, sy + 1 : sy + h] = obs[:, sy : sy + h - 1]
            obs[:, sy + h + 1 : sy + 2 * h] = obs[:, sy + h : sy + 2 * h - 1]
            obs[:, sy] = obs[:, 0]
            obs[:, sy + h] = obs[:, 1]
            obs[:, 0] = y_n
            obs[:, 1] = a
            obs[:, 2:sy] = rows
            if fresh:
                obs[idx, sy:] = 0.0
        else:  # [y(dt)/y_max, a] are adjacent rows of `out`
            obs = np.concatenate((out[2 * m - 1 : 2 * m + 1].T, rows), axis=1, dtype=np.float32)
            if fresh:
                obs[idx] = self._obs[idx]
        if smax > self._y_bound:  # only then can |y| / y_max exceed the observation bound
            obs[:, 0] = np.clip(obs[:, 0], -self._y_bound, self._y_bound)
        ref_n = rows[:, 0]
        e = y_n - ref_n
        reward = (a * a) * self._neg_lam - np.minimum(e * e, ERROR_CLIP)
        if any_viol:
            cost = np.add(v_force, v_rate, dtype=np.float64)
            if any_sat:
                cost += sat
        elif any_sat:
            cost = sat.astype(np.float64)
        else:
            cost = np.zeros(n)
        if fresh:
            reward[idx] = 0.0
        if any_viol or any_sat:
            # Fresh arrays: the previous info handed the old ones out.
            self._ep_cost = self._ep_cost + cost
            self._ep_viol = self._ep_viol + (cost > 0.0)
        limit = self.max_episode_steps
        done = False
        if limit is not None:
            if k > 0:
                if k >= limit:
                    truncated[:] = done = True
            elif k < 0:
                np.greater_equal(self._steps, limit, out=truncated)
                done = bool(truncated.any())
        if self._terminate:
            np.greater(cost, 0.0, out=terminated)
            self._prev_done = terminated | truncated
            self._any_done = bool(self._prev_done.any())
        else:
            self._prev_done = truncated
            self._any_done = done
        if self._unit_y:  # y_max = 1: the error is the force error already
            ref = ref_n.copy()
            err = e
        else:
            ref = ref_n * self.cfg.y_max
            err = y - ref
        info = {
            "cost": cost,
            "violations": {"force": v_force, "force_rate": v_rate, "actuator": sat},
            "episode_cost": self._ep_cost,
            "episode_violating_steps": self._ep_viol,
            "y": y,
            "ref": ref,
            "tracking_error": err,
            "privileged": {"x": x, "kh": self._kh},
        }
        return obs if not h else obs.copy(), reward, terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode is None:
            return None
        from safe_exo_env.render import render_frame

        y_max = self.cfg.y_max
        steps = self._steps if self._k < 0 else np.full(self.num_envs, self._k)
        refs = self._table[self._rows, np.minimum(steps, self._table.shape[1] - 1), 0]
        return tuple(
            render_frame(
                float(self._Z[0, i]),
                float(refs[i]) * y_max,
                float(self._Z[2, i]) * self.cfg.u_max,
                float(self._kh[i]) or 1.0,
                self.cfg,
            )
            for i in range(self.num_envs)
        )
