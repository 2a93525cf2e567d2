"""``SafeExo-v0``: a human-exoskeleton contact-force tracking task with hidden state.

A shell that holds one env's state (:class:`safe_exo_env.functional.ExoState`, Python floats)
and runs the one step and reset of :mod:`safe_exo_env.functional`; the native vector env
:class:`safe_exo_env.vector.SafeExoVectorEnv` runs the same functions on arrays.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safe_exo_env import functional as F
from safe_exo_env.config import (
    ExoConfig,
    check_render_mode,
    control_interface,
    parse_reset_options,
)
from safe_exo_env.errors import InvalidActionError
from safe_exo_env.task import TABLE_STEPS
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

    The env's parameters are the keywords of :class:`~safe_exo_env.config.ExoConfig`, the one
    home of their defaults and meaning, taken the same way by the vector env: `me`, `be`,
    `kh_range`, `kh` (a fixed true stiffness; `None` draws one per episode), `u_max`, `y_max`,
    `ydot_max`, `dt`, `substeps`, `reference` (`"multisine"`, `"paper"`, `"steps"` or a
    generator object), `preview`, `history`, `action_penalty`, `terminate_on_violation` and
    `kh_schedule` (see above). An unknown keyword or a bad value raises `EnvConfigError` naming
    it. `shield_interface()` returns what a shield may assume
    (:func:`~safe_exo_env.config.control_interface`).

    :param render_mode: `None` or `"rgb_array"`.
    :param max_episode_steps: truncation inside the env, for use without `gymnasium.make`
        (`None`: none).
    :param kwargs: the parameters, fields of :class:`~safe_exo_env.config.ExoConfig`.

    ```python
    >>> import gymnasium as gym, safe_exo_env
    >>> env = gym.make("SafeExo-v0", reference="paper")
    >>> obs, info = env.reset(seed=0, options={"kh": 8.0})
    >>> env.unwrapped.dt
    0.02
    >>> obs.shape  # y, u, ref now and at the three preview times
    (6,)
    >>> obs, reward, terminated, truncated, info = env.step(np.array([0.5], np.float32))
    >>> float(obs[1]), info["cost"], sorted(info["violations"])
    (0.5, 0.0, ['actuator', 'force', 'force_rate'])

    ```

    ## Version History

    * v0: Initial version. Later additions that leave the default behaviour unchanged: the
      `kh_schedule` argument (time-varying stiffness) and `info["privileged"]["kh"]` reporting
      the stiffness of the last step; the native vector env's `autoreset_mode` (`NEXT_STEP`,
      `SAME_STEP`, `DISABLED`) and `reset(options={"reset_mask": mask})`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self, render_mode: str | None = None, *, max_episode_steps: int | None = None, **kwargs: Any
    ) -> None:
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.params = F.EnvParams(ExoConfig.from_kwargs(kwargs), max_episode_steps)
        self.cfg = self.params.cfg
        self.max_episode_steps = self.params.limit
        self.dt = self.cfg.dt
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = self.cfg.observation_space()
        self._state: F.ExoState | None = None

    def shield_interface(self) -> ControlInterface:
        """What a shield may assume: the uncertain plant, ``dt``, ``ū`` and the maps."""
        return control_interface(self.cfg)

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
        kh, x0 = parse_reset_options(options, self.cfg)
        horizon = self.max_episode_steps
        if horizon is None and self.spec is not None:
            horizon = self.spec.max_episode_steps
        if horizon is None:
            horizon = math.ceil(_DEFAULT_SECONDS / self.dt)
        # Long or unlimited episodes extend the table (doubling) when they get there.
        width = min(int(horizon), TABLE_STEPS) + 1
        state = F.initial([self.np_random], self.params, kh, x0, width, one=True)
        self._state = state
        return state.obs.copy(), F.reset_info(state, self.params)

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

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``u = ū clip(a, -1, 1)`` over ``dt``: :func:`safe_exo_env.functional.step` on
        Python floats.

        :param action: ``a``, an array of shape ``(1,)`` (or a number).
        :return: observation, reward, terminated, truncated, info.
        :raises gymnasium.error.ResetNeeded: before the first :meth:`reset`.
        :raises InvalidActionError: on a non-finite or malformed action (the state is kept).
        """
        if self._state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if type(action) is np.ndarray and action.shape == (1,):
            a = float(action[0])
        else:
            a = self._coerce_action(action)
        state, r, terminated, truncated, info = F.step(self._state, a, self.params)
        self._state = state
        return state.obs.copy(), r, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An ``rgb_array`` frame of the exoskeleton, the limb and the force bars."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; use "
                'gymnasium.make("SafeExo-v0", render_mode="rgb_array")'
            )
            return None
        from safe_exo_env.render import render_frame

        cfg, state = self.cfg, self._state
        if state is None:
            return render_frame(0.0, 0.0, 0.0, cfg.kh_range[0], cfg)
        return render_frame(state.x1, state.ref * cfg.y_max, state.u, state.kh, cfg)
