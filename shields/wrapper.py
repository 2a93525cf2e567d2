"""Gymnasium wrappers around :class:`shields.logic.ShieldCore`: one env, or a vector env.

Both are thin adapters over the same core (in Python floats for one env, arrays for many,
see :mod:`shields.logic`): they read
the measured output from the observation, hand the proposals to the core, send what it decides
and report its ``info["shield"]`` (:data:`shields.logic.INFO_KEYS`). The shield reads only
what a real controller has: the measured output, the force it applied, and the certificate.
It never reads ``info["privileged"]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

from shields.actions import as_proposal, batch_proposals
from shields.certificate import Certificate
from shields.configure import ShieldBase, ShieldSettings
from shields.lanes import anywhere
from shields.learner import append_features
from shields.report import restarted_report


class BarrierShield(ShieldBase, gym.Wrapper, RecordConstructorArgs):
    """Estimator-based barrier shield for one env (He, Thomas & Sentis 2020, Fig. 2-3).

    Every step, the proposed action passes unless the barrier estimate ``B̂`` (35) calls for
    the backup ``u = k y``, or the proposal is not one finite admissible action (then the
    backup is applied and ``invalid_proposal`` is set). ``info["shield"]`` holds the keys of
    :data:`shields.logic.INFO_KEYS` as Python scalars (at reset those of
    :data:`shields.report.RESET_KEYS`). The reward is reduced by ``intervention_penalty`` per
    overridden step and by ``correction_penalty`` per unit of correction; the raw reward stays in
    ``info["shield"]["raw_reward"]``. With ``observe_shield`` the observation gains the shield's
    ``B̂``, mode or filter state (:mod:`shields.learner`). The vector version is
    :class:`VectorBarrierShield`.

    **Checked, not trusted** (:mod:`shields.monitor`). At every reset the first output is
    checked against the start the shield assumes (at rest, the state set through the reset
    option, or anywhere in ``ε̄0·Ω_c``), and after every step the measured output against the
    model (its slab must meet the hull of the vertex estimates), within the output error
    ``output_error``. ``info["shield"]["consistent"]`` is that verdict and
    ``info["shield"]["episode_inconsistencies"]`` counts the failed checks of the episode.
    Inside the guarantee no check fails. When one does, the shield's assumptions are false
    (another plant, another action scale, another start), and ``on_inconsistency`` says what
    follows: ``"backup"`` (default) holds the backup for the rest of the episode, ``"raise"``
    raises :class:`shields.errors.InconsistentDataError`, ``"warn"`` warns once per episode.

    **A stiffness that drifts** (:mod:`shields.drift`). With ``kh_rate_bound=ρ`` (the
    exoskeleton's ``|k̇h| ≤ ρ`` per second; ``coefficient_rate_bound`` for any plant) the
    shield switches on ``B̂ + R_k``, sound for any drift at that rate inside the polytope;
    ``info["shield"]["B_hat"]`` is that sum and ``info["shield"]["drift_bound"]`` its part
    ``R_k`` (0 without a rate bound).

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import safe_exo_env
        >>> from shields import BarrierShield
        >>> env = BarrierShield(gym.make("SafeExo-v0"))
        >>> obs, info = env.reset(seed=0)
        >>> info["shield"]["B_hat"]  # SafeExo-v0 starts at rest: ε̄0 = 0, B̂(0) = −1
        -1.0
        >>> obs, reward, terminated, truncated, info = env.step(np.array([0.1], np.float32))
        >>> info["shield"]["overridden"], info["cost"]
        (False, 0.0)
        >>> for _ in range(300):  # always ask for the largest force: the shield steps in
        ...     obs, reward, terminated, truncated, info = env.step(np.array([1.0], np.float32))
        ...     assert info["cost"] == 0.0
        >>> info["shield"]["episode_interventions"] > 0
        True

    :param env: the env to shield; configured from ``env.unwrapped.shield_interface()`` when
        it has one, else from the explicit interface options.
    :param certificate: a :class:`Certificate` or a path to one; None uses the env's.
    :param settings: the shield's options (:class:`shields.configure.ShieldSettings`, the
        one place they are documented); default all defaults.
    :param overrides: options of :class:`~shields.configure.ShieldSettings` by keyword
        (``b_upper=``, ``backup_band_rate=``, ``dt=``, ``action_map=``, ...), replacing
        those of ``settings``.
    :raises ShieldConfigError: for a keyword that is no option.
    """

    def __init__(
        self,
        env: gym.Env,
        certificate: Certificate | str | Path | None = None,
        *,
        settings: ShieldSettings | None = None,
        **overrides: Any,
    ) -> None:
        resolved = ShieldSettings.with_overrides(settings, **overrides)
        RecordConstructorArgs.__init__(
            self, certificate=certificate, settings=settings, **overrides
        )
        gym.Wrapper.__init__(self, env)
        self._configure(env, env.action_space, env.observation_space, None, certificate, resolved)
        self._shape = env.action_space.shape
        self.observation_space = self._observed_space

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env and the shield's estimator (Gymnasium's ``reset``).

        :param seed: the env's seed.
        :param options: the env's reset options (a start set through the interface's reset-state
            option gives ``ε̄0``).
        :return: the first observation and ``info``, with ``info["shield"]``.
        :raises InvalidStateError: for a start set outside ``Ω_c``, before the env resets.
        """
        eps0, x0 = self._start_bound(options)
        obs, info = self.env.reset(seed=seed, options=options)
        eps0 = None if eps0 is None else float(eps0[0])
        self.core.reset(self._omap.to_y(obs), eps0=eps0, x0=x0)
        info["shield"] = self.core.reset_report()
        return self._observation(obs), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env with the proposal, or the backup where the shield overrides it.

        :param action: the policy's proposal.
        :return: Gymnasium's ``(obs, reward, terminated, truncated, info)``, with
            ``info["shield"]``.
        """
        core = self.core
        decision = core.decide(as_proposal(action))
        if decision.backup:
            action = np.full(self._shape, decision.applied, core.action_dtype)
        obs, reward, terminated, truncated, info = self.env.step(action)
        core.observe(decision.u, self._omap.to_y(obs))
        info["shield"] = core.report(decision, reward)
        reward = self._shaped(reward, decision)
        return self._observation(obs), reward, terminated, truncated, info


class VectorBarrierShield(ShieldBase, VectorWrapper):
    """:class:`BarrierShield` for a :class:`gymnasium.vector.VectorEnv`: one batched core.

    Same options as :class:`BarrierShield`; ``info["shield"]`` holds the same keys
    (:data:`shields.logic.INFO_KEYS`) as arrays of shape ``(num_envs,)`` (at reset, as for one env,
    those of :data:`shields.report.RESET_KEYS`), ``consistent``, ``episode_inconsistencies`` and
    ``drift_bound`` included: the monitor's hold and its counter are per sub-env, and a sub-env that
    starts a new episode clears its own. A batch of actions must have shape ``(num_envs,)`` or
    ``(num_envs, 1)`` (else ``ValueError``). Handles the autoreset modes of Gymnasium's vector envs:
    a sub-env that starts a new episode (next-step and same-step autoreset, or
    ``reset(options={"reset_mask": m})`` in disabled mode) starts its estimator afresh, and only
    that sub-env's. In same-step mode, as ``SyncVectorEnv`` lays out its info, a finished sub-env's
    last step is reported in ``info["final_info"]["shield"]`` (mask
    ``info["final_info"]["_shield"]``) and its new episode's reset at the top level
    (:func:`shields.report.restarted_report`).

    Example:
        >>> import gymnasium as gym
        >>> import numpy as np
        >>> import safe_exo_env
        >>> from shields import VectorBarrierShield
        >>> envs = VectorBarrierShield(gym.make_vec("SafeExo-v0", num_envs=4))
        >>> obs, info = envs.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = envs.step(np.zeros((4, 1), np.float32))
        >>> info["shield"]["B_hat"].shape, info["cost"].sum()
        ((4,), np.float64(0.0))

    :param env: the vector env to shield (configured as :class:`BarrierShield` is).
    :param certificate: a :class:`Certificate` or a path to one; None uses the env's.
    :param settings: the shield's options (:class:`shields.configure.ShieldSettings`).
    :param overrides: options of :class:`~shields.configure.ShieldSettings` by keyword.
    :raises ShieldConfigError: for a keyword that is no option.
    """

    def __init__(
        self,
        env: VectorEnv,
        certificate: Certificate | str | Path | None = None,
        *,
        settings: ShieldSettings | None = None,
        **overrides: Any,
    ) -> None:
        VectorWrapper.__init__(self, env)
        resolved = ShieldSettings.with_overrides(settings, **overrides)
        self._configure(
            env,
            env.single_action_space,
            env.single_observation_space,
            env.num_envs,
            certificate,
            resolved,
        )
        mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        self._same_step = str(getattr(mode, "value", mode)) == "SameStep"
        self._pending_reset = np.zeros(self.num_envs, dtype=bool)
        self._shape = (self.num_envs, *env.single_action_space.shape)
        if self._observe:
            self.single_observation_space = self._observed_space
            self.observation_space = batch_space(self._observed_space, self.num_envs)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the vector env and the shield's estimators (Gymnasium's ``reset``).

        :param seed: the sub-envs' seeds.
        :param options: the env's reset options (the shield reads ``reset_mask``, and a start
            set through the interface's reset-state option gives ``ε̄0``).
        :return: the first observations and ``info``, with ``info["shield"]``.
        :raises InvalidStateError: for a start set outside ``Ω_c``, before the env resets.
        """
        # Read before the call: Gymnasium's vector envs pop the mask from the options.
        mask = None if options is None else options.get("reset_mask")
        mask = None if mask is None else np.array(mask, dtype=bool)
        eps0, x0 = self._start_bound(options)
        obs, info = self.env.reset(seed=seed, options=options)
        self.core.reset(self._omap.to_y(obs), mask, eps0, x0)
        if mask is None:
            self._pending_reset[:] = False
        else:
            self._pending_reset[mask] = False
        info = dict(info)
        info["shield"] = self.core.reset_report()
        return self._observation(obs), info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step every sub-env with its proposal, or the backup where the shield overrides it.

        :param actions: the policy's proposals, one per sub-env.
        :return: Gymnasium's ``(obs, rewards, terminations, truncations, info)``, with
            ``info["shield"]``.
        """
        core = self.core
        decision = core.decide(batch_proposals(actions, self.num_envs))
        if anywhere(decision.backup):
            actions = decision.applied.astype(core.action_dtype).reshape(self._shape)
        obs, reward, terminated, truncated, info = self.env.step(actions)
        y = self._omap.to_y(obs)
        done = np.logical_or(terminated, truncated)
        final = self._same_step and anywhere(done)
        if final:  # obs is already the next episode's first; the last one is in final_obs
            y_first = y
            y = y.copy()
            y[done] = self._omap.to_y(np.stack(info["final_obs"][done]))
        resetting = self._pending_reset  # next-step autoreset: this step was a reset
        counted = None  # every env's step counts, unless some were autoreset steps
        if anywhere(resetting):
            counted = ~resetting
        core.observe(decision.u, y, counted)
        if counted is not None:
            core.reset(y, resetting)
        report = core.report(decision, reward, counted=counted)
        info = dict(info)
        if final:  # Gymnasium's layout: the finished step under final_info, the reset on top
            if self._observe:
                info["final_obs"] = self._final_observations(info["final_obs"], done)
            info["final_info"] = {
                **info.get("final_info", {}),
                "shield": report,
                "_shield": done.copy(),
            }
            core.reset(y_first, done)
            report = restarted_report(report, core.reset_report(), done)
        elif not self._same_step:
            self._pending_reset = done
        reward = self._shaped(reward, decision, counted=counted)
        info["shield"] = report
        info["_shield"] = core.all_envs
        return self._observation(obs), reward, terminated, truncated, info

    def _final_observations(self, final_obs: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Same-step autoreset: each finished episode's last observation, with the shield's
        features at its end (before its estimator restarts)."""
        core, out = self.core, final_obs.copy()
        for i in np.flatnonzero(done):
            out[i] = append_features(
                final_obs[i], self._observe, core.b_hat[i], core.backup[i], core.theta[i]
            )
        return out
