"""``SafeExo-v0``: a human-exoskeleton contact-force tracking task with hidden state.

A thin shell over the functional core (:mod:`safe_exo_env.functional`,
:mod:`safe_exo_env.dynamics`) that holds one env's state as Python floats; its batched twin is
:class:`safe_exo_env.vector.SafeExoVectorEnv`.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safe_exo_env import dynamics, schedules
from safe_exo_env import functional as F
from safe_exo_env.config import ExoConfig, control_interface, parse_reset_options
from safe_exo_env.errors import EnvConfigError, InvalidActionError
from safe_exo_env.ops import FLOAT
from safe_exo_env.references import ReferenceGenerator
from safe_exo_env.schedules import KhSchedule
from shields.interface import ControlInterface

#: Default reference-table horizon when neither the env nor its spec limits the episode.
_DEFAULT_SECONDS = 20.0


class SafeExoEnv(gym.Env):
    """
    ## Description

    A one-degree-of-freedom exoskeleton pushes on a human limb; the controller must make the
    contact force `y` track the force `ref(t)` the human asks for. The plant is the paper's
    (He, Thomas, Sentis, ACC 2020, Section V): `P(s) = kh / (me s² + be s + kh)`, `me = 1`,
    `be = 12`, with the human stiffness `kh` unknown inside `[4, 12]` (drawn per episode).
    The true state lives in the observable canonical coordinates (4)-(5),
    `x1 = y`, `x2 = ẏ + (be/me) y`, and is never observed: a controller sees only the force it
    applied and the force it measured, as a real exoskeleton does. The input is held over each
    control period `dt` (default 0.02 s, 50 Hz) and the discretisation is exact (ZOH through the
    matrix exponential). Safety constraints (28)-(29): `|y| <= 1`, `|ẏ| <= 12`, `|u| <= 1.2`.

    ## Action Space

    `Box(-1, 1, (1,), float32)`, the actuator force `u = ū a`, `ū = 1.2`. A finite action
    outside `[-1, 1]` is saturated to `±ū` (the actuator cannot exceed it) and that step counts
    an `actuator` violation; a non-finite action raises `InvalidActionError`.

    | Num | Action          | Min  | Max |
    |-----|-----------------|------|-----|
    | 0   | `u / ū`         | -1.0 | 1.0 |

    ## Observation Space

    `Box` of float32, shape `(3 + P + 2H,)` with `P = len(preview)` (default 3) and
    `H = history` (default 0). Index 0 is the measured output, so a shield reads it with
    `ObsOutputMap(index=0, scale=y_max)`. `R` is the reference generator's bound over `y_max`
    (1.3 by default). `Y = 10 max(y_max, ū) / y_max` (12 by default; from rest `|y| <= ū`)
    only keeps the bounds finite: reward, cost and `info` use the unclipped force.
    `t = k dt` after `k` steps.

    | Num               | Observation                                          | Min  | Max |
    |-------------------|------------------------------------------------------|------|-----|
    | 0                 | `y / y_max`, the contact force now (clipped at ±Y)   | -Y   | Y   |
    | 1                 | `u / ū` applied over the last step (0 at reset)      | -1.0 | 1.0 |
    | 2                 | `ref(t) / y_max`                                     | -R   | R   |
    | 3 .. 2+P          | `ref(t + d_p) / y_max`, `preview d = (0.2, 0.5, 1.0)` s | -R | R   |
    | 3+P .. 2+P+H      | `y / y_max` j = 1..H steps ago (0 before the start)  | -Y   | Y   |
    | 3+P+H .. 2+P+2H   | `u / ū` applied j = 1..H steps before (0 before)     | -1.0 | 1.0 |

    ## Task and references

    Track the reference contact force. `reference="multisine"` (default): slow sums of three
    sines (0.02-0.12 Hz, random phases, peak over 20 s uniform in [0.7, 1.3]), so about half
    the episodes ask for more than the limit; an unshielded PI tracker of it
    (`u = 4 e + 8 ∫e`, anti-windup) breaks `|y| <= 1` in 44% of the episodes, while the same
    tracker of the reference clipped to ±0.97 breaks it in 2% at a tracking RMSE of 0.076
    instead of 0.069. `"paper"`: `1.2 sin(0.05·2π t)`, the paper's unsafe reference.
    `"steps"`: random smoothed steps. See :mod:`safe_exo_env.references`.

    ## Rewards

    *r = -min(e², 4) - λ a²*, with *e = (y - ref) / y_max* at the end of the step (`y` and
    `ref` at `t_{k+1}`), `a` the applied (saturated) action and `λ = action_penalty = 0.01`;
    so *-4.01 <= r <= 0*. Safety is not in the reward: `info["cost"]` counts the constraints
    violated during the step (0, 1, 2 or 3).

    Constraints are checked on the true state at `M + 1` sub-samples of each step
    (`τ_m = m dt/M`, m = 0..M: both ends, so a violation in progress at a control sample counts
    in both steps), so a violation cannot hide between control samples: between sub-samples a
    peak exceeds the largest sample by at most `(dt/M)²/8 · max|ÿ|` (likewise `|ẏ|` with
    `max|y⃛|`), where `|ÿ| <= kh_max/me (ū + y_max) + be/me ẏ_max = 170.4` and
    `|y⃛| <= kh_max/me ẏ_max + be/me max|ÿ| = 2188.8` on the constraint box. `M` is the
    smallest count that puts both below 1e-4 of the limits: `M = 10` at the default `dt`
    (8.5e-5 on `|y|`, 9.2e-5 relative on `|ẏ|`); it grows in proportion to `dt`.

    ## Starting State

    At rest, `x = 0`, unless `reset(options={"state": x0})` gives the true canonical state.
    `kh` is uniform in `kh_range` unless fixed by the `kh` argument or `options={"kh": kh}`.

    ## Time-varying stiffness (outside the guarantee)

    The paper's estimator, hence the shield's guarantee, assumes that the parameters are
    constant. A human's stiffness changes within a movement (co-contraction): with
    `kh_schedule` the true `kh` moves inside `kh_range` during the episode
    (:mod:`safe_exo_env.schedules`), so that this case can be measured. `kh` is held over each
    control period and takes evenly spaced levels of `kh_range` (the exact ZOH maps of every
    level are built when the env is made):

    * `KhSchedule.piecewise(every=M, levels=L)` (or `{"kind": "piecewise", "every": M}`): every
      `M` steps a level drawn uniformly among `L` (default 2: the ends of `kh_range`);
    * `KhSchedule.rate_limited(rate)` (or `{"kind": "rate-limited", "rate": rate}`): ramps
      between random targets, `|kh(t_{k+1}) - kh(t_k)| / dt <= rate` (levels `<= rate dt` apart).

    The episode starts at the level nearest to the drawn `kh` (or `options={"kh": kh}`); the
    draws come from the env's generator, so the vector env gives the same schedules.
    `info["privileged"]["kh"]` is the stiffness over the last step (at reset: the first).

    ## Episode End

    No termination by default (`terminate_on_violation=True` ends the episode at the first step
    with `cost > 0`). `gymnasium.make` truncates after 1000 steps (20 s at 50 Hz).

    ## Info

    `cost`, `violations = {"force", "force_rate", "actuator"}` (bools), `episode_cost` and
    `episode_violating_steps` (running totals, for `Monitor(info_keywords=...)`), `y`, `ref`,
    `tracking_error = y - ref` (the tracking RMSE is its root mean square), and
    `privileged = {"x": true state copy, "kh": true kh}`: for evaluation and plots only, no
    agent or shield may read it.

    ## Arguments

    Bad values raise `EnvConfigError` naming the argument. `shield_interface()` returns what a
    shield may assume (:func:`~safe_exo_env.config.control_interface`).

    :param render_mode: `None` or `"rgb_array"`.
    :param me: exoskeleton mass (1).
    :param be: damping (12).
    :param kh_range: the interval of the human stiffness (`(4, 12)`).
    :param kh: a fixed true stiffness inside `kh_range`; `None` (default) draws one per episode.
    :param u_max: actuator limit `ū` (1.2).
    :param y_max: contact-force limit (1).
    :param ydot_max: force-rate limit (12).
    :param dt: control period in seconds (0.02).
    :param substeps: constraint sub-samples `M` per step; `None` (default): automatic.
    :param reference: `"multisine"` (default), `"paper"`, `"steps"` or a generator object.
    :param preview: future times (s) at which the reference is observed (`(0.2, 0.5, 1.0)`).
    :param history: number of past `y` and `u` samples in the observation (0).
    :param action_penalty: weight `λ` of `a²` in the reward (0.01).
    :param terminate_on_violation: end the episode at the first step with `cost > 0` (False).
    :param max_episode_steps: truncation inside the env, for use without `gymnasium.make`
        (`None`: none).
    :param kh_schedule: a time-varying true stiffness (a `KhSchedule` or a dict of its fields;
        outside the guarantee, see above); `None` (default): constant within an episode.

    ```python
    >>> import gymnasium as gym, safe_exo_env
    >>> env = gym.make("SafeExo-v0", reference="paper")
    >>> obs, info = env.reset(seed=0, options={"kh": 8.0})
    >>> env.unwrapped.dt
    0.02

    ```

    ## Version History

    * v0: Initial version. Later additions that leave the default behaviour unchanged: the
      `kh_schedule` argument (time-varying stiffness) and `info["privileged"]["kh"]` reporting
      the stiffness of the last step.
    :raises EnvConfigError: for an unknown ``render_mode`` or a ``max_episode_steps``
        that is not None or an int >= 1.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        me: float = 1.0,
        be: float = 12.0,
        kh_range: tuple[float, float] = (4.0, 12.0),
        kh: float | None = None,
        u_max: float = 1.2,
        y_max: float = 1.0,
        ydot_max: float = 12.0,
        dt: float = 0.02,
        substeps: int | None = None,
        reference: str | ReferenceGenerator = "multisine",
        preview: tuple[float, ...] = (0.2, 0.5, 1.0),
        history: int = 0,
        action_penalty: float = 0.01,
        terminate_on_violation: bool = False,
        max_episode_steps: int | None = None,
        kh_schedule: KhSchedule | dict[str, Any] | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise EnvConfigError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if max_episode_steps is not None and not (
            isinstance(max_episode_steps, int | np.integer) and max_episode_steps >= 1
        ):
            raise EnvConfigError(
                f"max_episode_steps must be None or an int >= 1, got {max_episode_steps!r}"
            )
        self.cfg = ExoConfig(
            me=me,
            be=be,
            kh_range=kh_range,
            kh=kh,
            u_max=u_max,
            y_max=y_max,
            ydot_max=ydot_max,
            dt=dt,
            substeps=substeps,
            reference=reference,
            preview=preview,
            history=history,
            action_penalty=action_penalty,
            terminate_on_violation=terminate_on_violation,
            kh_schedule=kh_schedule,
        )
        # A schedule's levels get their maps once; constant stiffness builds them per episode.
        self._maps = None if self.cfg.kh_schedule is None else schedules.level_maps(self.cfg)
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self.dt = self.cfg.dt
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = self.cfg.observation_space()
        self._started = False

    def shield_interface(self) -> ControlInterface:
        """What a shield may assume: the uncertain plant, ``dt``, ``ū`` and the maps."""
        return control_interface(self.cfg)

    # -- reset ----------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: draw ``kh`` and the reference from ``self.np_random``.

        :param seed: seeds ``self.np_random`` (Gymnasium's convention).
        :param options: ``{"kh": kh, "state": x0}``, either key optional: the true stiffness
            (inside ``kh_range``) and the true canonical initial state.
        :return: the first observation and the reset ``info``.
        """
        super().reset(seed=seed)
        cfg = self.cfg
        kh_opt, x0 = parse_reset_options(options, cfg)
        kh, signals, self._key = F.draw_episodes([self.np_random], cfg, kh_opt)
        kh, self._level, phi, clear, rows = schedules.episode_maps(kh, cfg, self._maps)
        self._target = self._level
        # One env's maps as Python floats: the step is plain float arithmetic.
        self._phi = tuple(phi[:, 0].tolist())
        self._clear = tuple(clear[:, 0].tolist())
        self._rows = rows[:, :, 0]
        self._kh = float(kh[0])
        self._signal = signals[0]
        horizon = self.max_episode_steps
        if horizon is None and self.spec is not None:
            horizon = self.spec.max_episode_steps
        if horizon is None:
            horizon = math.ceil(_DEFAULT_SECONDS / cfg.dt)
        # Long or unlimited episodes extend the table (doubling) when they get there.
        horizon = min(int(horizon), F.TABLE_STEPS)
        self._ref_rows = F.reference_rows(signals, cfg, 0, horizon + 1)[0].tolist()
        self._x1, self._x2 = (0.0, 0.0) if x0 is None else tuple(x0[0].tolist())
        self._near = True  # the initial state is measured by the first step
        self._u = 0.0
        self._k = 0
        self._ep_cost, self._ep_viol = 0.0, 0
        row = self._ref_rows[0]
        self._obs = F.initial_observation(self._x1, row, cfg, FLOAT)
        self._started = True
        return self._obs.copy(), F.reset_info(self._x1, self._x2, row[0], self._kh, cfg, FLOAT)

    @staticmethod
    def _coerce_action(action: Any) -> float:
        try:
            arr = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise InvalidActionError(
                f"action must be a finite number or array of shape (1,), got {action!r}"
            ) from None
        if arr.size != 1 or arr.ndim > 1:
            raise InvalidActionError(
                f"action must have shape (1,), got shape {arr.shape} ({action!r})"
            )
        return float(arr.reshape(-1)[0])

    # -- step -------------------------------------------------------------------------------------
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``u = ū clip(a, -1, 1)`` over ``dt``; the functional core on Python floats.

        :param action: ``a``, an array of shape ``(1,)`` (or a number).
        :return: observation, reward, terminated, truncated, info.
        :raises gymnasium.error.ResetNeeded: before the first :meth:`reset`.
        :raises InvalidActionError: on a non-finite or malformed action (the state is kept).
        """
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        if type(action) is np.ndarray and action.shape == (1,):
            a = float(action[0])
        else:
            a = self._coerce_action(action)
        cfg = self.cfg
        if self._maps is not None:
            self._advance_kh()
        a, saturated = F.saturate(a, FLOAT)
        u = cfg.u_max * a
        x1, x2 = self._x1, self._x2
        n1, n2 = dynamics.transition(self._phi, x1, x2, u)
        force, rate, self._near = dynamics.violations(
            self._clear, self._rows, x1, x2, u, n1, n2, self._near, cfg, FLOAT
        )
        self._x1, self._x2, self._u = n1, n2, u
        k = self._k = self._k + 1
        if k >= len(self._ref_rows):
            n = len(self._ref_rows)
            self._ref_rows += F.reference_rows([self._signal], cfg, n, 2 * n)[0].tolist()
        row = self._ref_rows[k]
        F.observe(self._obs, n1, a, row, cfg, FLOAT)
        c = F.cost(force, rate, saturated)
        self._ep_cost, self._ep_viol = F.tally(self._ep_cost, self._ep_viol, c, FLOAT)
        ep_cost, ep_viol = self._ep_cost, self._ep_viol
        info = F.step_info(
            c, force, rate, saturated, ep_cost, ep_viol, n1, n2, row[0], self._kh, cfg, FLOAT
        )
        return (
            self._obs.copy(),
            F.reward(n1, row[0], a, cfg, FLOAT),
            F.terminal(c, cfg, FLOAT),
            F.truncated(k, self.max_episode_steps),
            info,
        )

    def _advance_kh(self) -> None:
        """The scheduled stiffness of the coming step (:func:`schedules.advance` on a batch
        of one); its maps are selected only when it changes."""
        maps = self._maps
        level, self._target = schedules.advance(
            self.cfg.kh_schedule,  # type: ignore[arg-type]
            self._key,
            np.array([self._k]),
            self._level,
            self._target,
            len(maps.levels),  # type: ignore[union-attr]
        )
        if level[0] != self._level[0]:
            kh, phi, rows = maps.at(int(level[0]))  # type: ignore[union-attr]
            self._phi, self._rows, self._kh = tuple(phi.tolist()), rows, float(kh)
        self._level = level

    def render(self) -> np.ndarray | None:
        """An ``rgb_array`` frame of the exoskeleton, the limb and the force bars."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; use "
                'gymnasium.make("SafeExo-v0", render_mode="rgb_array")'
            )
            return None
        from safe_exo_env.render import render_frame

        cfg = self.cfg
        if not self._started:
            return render_frame(0.0, 0.0, 0.0, cfg.kh_range[0], cfg)
        k = min(self._k, len(self._ref_rows) - 1)
        return render_frame(self._x1, self._ref_rows[k][0] * cfg.y_max, self._u, self._kh, cfg)
