"""Verification targets: a vector-env factory, its shield and samplers of the true parameters.

Two are built in: ``exo`` (``SafeExo-v0``'s native vector env behind
``VectorBarrierShield(venv)``, configured from the env's own shield interface, with the paper's
backup and with the backup band at :data:`BACKUP_BAND_RATE`) and
``third-order`` (the README's "shield your own env" example, :mod:`agents.examples.third_order`,
as a :class:`gymnasium.vector.SyncVectorEnv` of single envs, shielded with every piece passed
explicitly). Another plant plugs into :func:`agents.verification.verify.run_verify` as one more
:class:`Target`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import SyncVectorEnv, VectorEnv

from agents.examples import third_order
from agents.training.config import shielded_arm_shield_kwargs
from agents.verification.defaults import TARGET_NAMES
from agents.verification.policies import POLICIES
from safe_exo_env.exo import PAPER_KH_RANGE, PAPER_U_MAX, PAPER_Y_MAX
from safe_exo_env.schedules import KhSchedule
from shields import (
    BarrierShield,
    LinearActionMap,
    ObsOutputMap,
    VectorBarrierShield,
    load_problem,
)

#: Starts of an episode: at rest (the env's default) or drawn inside Ω_c.
STARTS = ("rest", "inside")

#: The shield setting of the paper: in backup mode the shield applies ``u = k·y_k``.
PAPER_BACKUP = "paper backup"
#: The shielded arm's shield keywords (the ``shield_kwargs`` of ``agents/hyperparams/ppo.yml``,
#: their one home), which the exo target also verifies.
ARM_SHIELD_KWARGS = shielded_arm_shield_kwargs()
#: ``r`` (1/s) of the shielded arm's backup band (``VectorBarrierShield(...,
#: backup_band_rate=r)``), chosen under PPO by ``benchmarks/bench_options.py``.
BACKUP_BAND_RATE = ARM_SHIELD_KWARGS["backup_band_rate"]


#: The time-varying stiffness of the exo target's "outside the guarantee" group: the red
#: team's switching between the ends of ``kh_range``, and a ramp at 40 stiffness units/s.
PIECEWISE_KH = KhSchedule.piecewise(every=4, levels=2)
RATE_LIMITED_KH = KhSchedule.rate_limited(40.0)
#: The exo target's group inside the extended guarantee: ``kh(t)`` rate-limited at each of
#: these rates (1/s), shielded with ``kh_rate_bound`` at the same rate (:mod:`shields.drift`);
#: the last is the outside group's ramp, certified: there the shield is mostly in backup
#: under the policies that push toward the boundary.
DRIFT_RATES = (0.2, 1.0, 4.0, RATE_LIMITED_KH.rate)
#: The name of that group in the report.
RATE_GROUP = "rate-bounded stiffness, inside the extended guarantee"
#: The outside group's shields let the monitor only warn, so that its runs are the shield's
#: without the monitor's hold and its flags are counted on them (detection, in the report).
OUTSIDE_SHIELD = {"on_inconsistency": "warn"}


def drift_case(rate: float) -> ParamCase:
    """The exo's ``kh(t)`` rate-limited at ``rate`` per second, certified at that rate.

    :param rate: ``ρ``, both the env's schedule rate and the shield's ``kh_rate_bound``.
    """
    return ParamCase(
        f"kh(t) rate<={rate:g}/s",
        lambda rng: {},
        env_kwargs={"kh_schedule": KhSchedule.rate_limited(rate)},
        shield_settings={"kh_rate_bound": rate},
        group=RATE_GROUP,
    )


@dataclass(frozen=True)
class ParamCase:
    """A way to pick the true plant: ``sample(rng)`` returns one episode's ``reset`` options.

    :param label: the plant column of the table.
    :param sample: one episode's ``reset`` options from a generator.
    :param env_kwargs: arguments of the env this case needs (its episodes run in an env of
        their own), e.g. ``{"kh_schedule": ...}``.
    :param guaranteed: whether the case is inside the shield's assumptions; a case outside
        them (a time-varying plant: the paper assumes constant parameters) is run and
        reported as its own group but does not decide PASS or FAIL.
    :param shield_settings: keywords the case adds to every shield setting's (e.g. the
        ``kh_rate_bound`` its drift is certified with); its episodes run in an env of their
        own, so the shield is built for them alone.
    :param group: the named group of the report the case belongs to (None: the main table,
        or the group outside the guarantee).
    """

    label: str
    sample: Callable[[np.random.Generator], dict[str, Any]]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    guaranteed: bool = True
    shield_settings: dict[str, Any] = field(default_factory=dict)
    group: str | None = None


@dataclass(frozen=True)
class ShieldCase:
    """A shield setting: the shield column of the table and the keywords that make it.

    :param label: the shield column of the table.
    :param settings: keywords of the target's ``make_shield`` (those of
        :class:`shields.VectorBarrierShield`, e.g. ``{"backup_band_rate": -0.2}``); empty: the
        target's shield as it is.
    """

    label: str
    settings: dict[str, Any] = field(default_factory=dict)


#: Every target's first shield setting: its shield as configured, with the paper's backup.
PAPER_SHIELD = ShieldCase(PAPER_BACKUP)
#: The switch thresholds of the shielded arm: ``b_upper = 0`` asks for the highest sound one
#: (the shield uses ``min(b_upper, −m)``), the hysteresis width kept at the paper's 0.01.
ARM_THRESHOLDS = {k: ARM_SHIELD_KWARGS[k] for k in ("b_upper", "b_lower")}
#: The shielded arm's setting, :data:`ARM_SHIELD_KWARGS`: the backup band at
#: :data:`BACKUP_BAND_RATE` (in backup mode the proposal passes clipped into
#: ``[k·y_k − δ̄, k·y_k + δ̄]``, :mod:`shields.margin`) and :data:`ARM_THRESHOLDS`.
BAND_SHIELD = ShieldCase(
    f"band r={BACKUP_BAND_RATE:g}, B̄={ARM_THRESHOLDS['b_upper']:g}", dict(ARM_SHIELD_KWARGS)
)


@dataclass(frozen=True)
class Target:
    """What ``verify`` runs on.

    :param name: label.
    :param make_vec_env: ``(reference, dt, steps, num_envs, **env_kwargs) -> VectorEnv``
        (``dt`` None: the env's default; ``env_kwargs`` those of a :class:`ParamCase`); its
        ``reset(seed=[...], options={key: array (num_envs, ...)})`` takes one seed and one row
        of every option per sub-env.
    :param make_shield: ``(venv, **settings) -> VectorBarrierShield``, ``settings`` those of
        a :class:`ShieldCase` (none for the first, usually).
    :param parameters: the true-plant cases (vertices and interior).
    :param references: reference names of the env, the default first; the tracker runs on all.
    :param feedforward: the tracker's action per unit of observed reference (inverse DC gain).
    :param episodes: default episodes per scenario.
    :param starts: the starts the env supports (``"inside"`` needs a ``"state"`` option).
    :param policies: the policies that make sense on it (the tracker needs the reference in
        the observation).
    :param output_index: where the observation holds the output ``y``.
    :param shields: the shield settings, the default first; the others run on the plant cases
        inside the guarantee (:func:`agents.verification.runner.default_scenarios`).
    """

    name: str
    make_vec_env: Callable[..., VectorEnv]
    make_shield: Callable[..., VectorBarrierShield]
    parameters: tuple[ParamCase, ...]
    references: tuple[str, ...]
    feedforward: float
    episodes: int
    starts: tuple[str, ...] = STARTS
    policies: tuple[str, ...] = POLICIES
    output_index: int = 0
    shields: tuple[ShieldCase, ...] = (PAPER_SHIELD,)


class RowOptions(gym.Wrapper):
    """Lets a sub-env of a :class:`SyncVectorEnv` take its own row of batched reset options.

    ``SyncVectorEnv`` hands the same ``options`` to every sub-env; this wrapper of sub-env
    ``index`` keeps ``{key: value[index]}``.

    :param env: the single env.
    :param index: its position in the vector env.
    """

    # each sub-env gets its own row of the options the shield read: actions, observations
    # and the start pass unchanged (shields.visibility)
    shield_transparent = True

    def __init__(self, env: gym.Env, index: int) -> None:
        super().__init__(env)
        self.index = int(index)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the sub-env with its own row of the batched ``options``.

        :param seed: the sub-env's seed.
        :param options: ``{key: array (num_envs, ...)}`` (None: no options).
        :return: the sub-env's first observation and ``info``.
        """
        if options is not None:
            options = {key: value[self.index] for key, value in options.items()}
        return self.env.reset(seed=seed, options=options)


def sync_vector_env(make_env: Callable[[], gym.Env], num_envs: int) -> SyncVectorEnv:
    """``num_envs`` single envs from ``make_env`` stepped in turn, with per-env reset options.

    :param make_env: builds one single env.
    :param num_envs: number of sub-envs.
    """
    return SyncVectorEnv([lambda i=i: RowOptions(make_env(), i) for i in range(num_envs)])


def _exo_vec_env(
    reference: str, dt: float | None, steps: int, num_envs: int, **env_kwargs: Any
) -> VectorEnv:
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    kwargs: dict[str, Any] = {"reference": reference, "max_episode_steps": steps, **env_kwargs}
    if dt is not None:
        kwargs["dt"] = dt
    return gym.make_vec(
        "SafeExo-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )


def _exo_target() -> Target:
    lo, hi = PAPER_KH_RANGE
    return Target(
        name="exo",
        make_vec_env=_exo_vec_env,
        make_shield=VectorBarrierShield,
        parameters=(
            ParamCase(f"kh={lo:g}", lambda rng: {"kh": lo}),
            ParamCase(f"kh={hi:g}", lambda rng: {"kh": hi}),
            ParamCase(f"kh~U({lo:g},{hi:g})", lambda rng: {"kh": float(rng.uniform(lo, hi))}),
            # Outside the guarantee: kh(t) moves in [lo, hi] within the episode (from the env's
            # draw), against the paper's assumption of constant parameters.
            *(drift_case(rate) for rate in DRIFT_RATES),
            ParamCase(
                "kh(t) piecewise",
                lambda rng: {},
                env_kwargs={"kh_schedule": PIECEWISE_KH},
                guaranteed=False,
                shield_settings=OUTSIDE_SHIELD,
            ),
            ParamCase(
                "kh(t) rate-limited",
                lambda rng: {},
                env_kwargs={"kh_schedule": RATE_LIMITED_KH},
                guaranteed=False,
                shield_settings=OUTSIDE_SHIELD,
            ),
        ),
        references=("multisine", "paper"),
        feedforward=PAPER_Y_MAX / PAPER_U_MAX,  # the action of ref = y at DC gain 1
        episodes=20,
        shields=(PAPER_SHIELD, BAND_SHIELD),
    )


def third_order_module() -> ModuleType:
    """The example env's module, :mod:`agents.examples.third_order`."""
    return third_order


def _third_order_pieces(dt: float) -> dict[str, Any]:
    return {
        "certificate": third_order.CERTIFICATE_FILE,
        "plant": load_problem(third_order.PLANT_FILE).plant,
        "dt": dt,
        "u_max": 1.0,
        "action_map": LinearActionMap(1.0),
        "output_map": ObsOutputMap(index=0),
    }


def third_order_shield(env: gym.Env) -> BarrierShield:
    """The README's "shield your own env": every piece passed explicitly.

    :param env: a :class:`~agents.examples.third_order.ThirdOrderEnv` (possibly wrapped).
    """
    return BarrierShield(env, **_third_order_pieces(env.unwrapped.dt))


def third_order_vector_shield(venv: VectorEnv, **settings: Any) -> VectorBarrierShield:
    """:func:`third_order_shield` for a vector env of the example.

    :param venv: a vector env of :class:`~agents.examples.third_order.ThirdOrderEnv`.
    :param settings: further keywords of :class:`shields.VectorBarrierShield` (a
        :class:`ShieldCase`'s), e.g. ``backup_band_rate``.
    """
    return VectorBarrierShield(venv, **_third_order_pieces(venv.get_attr("dt")[0]), **settings)


def _third_order_target() -> Target:
    def make(reference: str, dt: float | None, steps: int, num_envs: int) -> VectorEnv:
        kwargs: dict[str, Any] = {"reference": reference, "max_episode_steps": steps}
        if dt is not None:
            kwargs["dt"] = dt
        return sync_vector_env(lambda: third_order.ThirdOrderEnv(**kwargs), num_envs)

    box = load_problem(third_order.PLANT_FILE).plant
    lo_a, hi_a = box.a.min(axis=0), box.a.max(axis=0)
    lo_b, hi_b = box.b.min(axis=0), box.b.max(axis=0)

    def corner(rng: np.random.Generator) -> dict[str, Any]:
        i = int(rng.integers(box.n_vertices))
        return {"a": box.a[i].copy(), "b": box.b[i].copy()}

    return Target(
        name="third-order",
        make_vec_env=make,
        make_shield=third_order_vector_shield,
        parameters=(
            ParamCase("corner a-lo b-hi", lambda rng: {"a": lo_a, "b": hi_b}),
            ParamCase("corner random", corner),
            ParamCase(
                "interior",
                lambda rng: {"a": rng.uniform(lo_a, hi_a), "b": rng.uniform(lo_b, hi_b)},
            ),
        ),
        references=("multisine", "sine"),
        feedforward=1.0,  # nominal DC gain 6/6
        episodes=2,
    )


TARGETS: dict[str, Callable[[], Target]] = dict(
    zip(TARGET_NAMES, (_exo_target, _third_order_target), strict=True)
)
