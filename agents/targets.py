"""Verification targets: a vector-env factory, its shield and samplers of the true parameters.

Two are built in: ``exo`` (``SafeExo-v0``'s native vector env behind
``VectorBarrierShield(venv)``, configured from the env's own shield interface, with the paper's
backup and with the backup band at :data:`BACKUP_BAND_RATE`) and
``third-order`` (the README's "shield your own env" example, :mod:`agents.examples.third_order`,
as a :class:`gymnasium.vector.SyncVectorEnv` of single envs, shielded with every piece passed
explicitly). Another plant plugs into :func:`agents.verify.run_verify` as one more
:class:`Target`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import SyncVectorEnv, VectorEnv

from agents.errors import AgentInputError
from agents.examples import third_order
from agents.verify_policies import POLICIES
from safe_exo_env.exo import PAPER_KH_RANGE, PAPER_U_MAX, PAPER_Y_MAX
from safe_exo_env.schedules import KhSchedule
from shields import (
    BarrierShield,
    Certificate,
    LinearActionMap,
    ObsOutputMap,
    VectorBarrierShield,
    load_problem,
    synthesize,
)

#: Starts of an episode: at rest (the env's default) or drawn inside Ω_c.
STARTS = ("rest", "inside")

#: The shield setting of the paper: in backup mode the shield applies ``u = k·y_k``.
PAPER_BACKUP = "paper backup"
#: ``r`` (1/s) of the backup band the exo target also verifies (``VectorBarrierShield(...,
#: backup_band_rate=r)``): the value ``benchmarks/bench_options.py`` measures under PPO.
BACKUP_BAND_RATE = -0.2


#: The time-varying stiffness of the exo target's "outside the guarantee" group: the red
#: team's switching between the ends of ``kh_range``, and a ramp at 40 stiffness units/s.
PIECEWISE_KH = KhSchedule.piecewise(every=4, levels=2)
RATE_LIMITED_KH = KhSchedule.rate_limited(40.0)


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
    """

    label: str
    sample: Callable[[np.random.Generator], dict[str, Any]]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    guaranteed: bool = True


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
#: The switch thresholds of the shielded arm (``agents/hyperparams/ppo.yml``): ``b_upper = 0``
#: asks for the highest sound one (the shield uses ``min(b_upper, −m)``), the hysteresis width
#: kept at the paper's 0.01.
ARM_THRESHOLDS = {"b_upper": 0.0, "b_lower": -0.01}
#: The shielded arm's setting: the backup band at :data:`BACKUP_BAND_RATE` (in backup mode the
#: proposal passes clipped into ``[k·y_k − δ̄, k·y_k + δ̄]``, :mod:`shields.margin`) and
#: :data:`ARM_THRESHOLDS`.
BAND_SHIELD = ShieldCase(
    f"band r={BACKUP_BAND_RATE:g}, B̄=0", {"backup_band_rate": BACKUP_BAND_RATE, **ARM_THRESHOLDS}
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
        inside the guarantee (:func:`agents.verify_runner.default_scenarios`).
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
            ParamCase(
                "kh(t) piecewise",
                lambda rng: {},
                env_kwargs={"kh_schedule": PIECEWISE_KH},
                guaranteed=False,
            ),
            ParamCase(
                "kh(t) rate-limited",
                lambda rng: {},
                env_kwargs={"kh_schedule": RATE_LIMITED_KH},
                guaranteed=False,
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


def _env_class(spec: str) -> type[gym.Env]:
    """The class named by ``MODULE:CLASS`` (``--env``)."""
    module, sep, name = spec.partition(":")
    if not (sep and module and name):
        raise AgentInputError(f"--env must be MODULE:CLASS, got {spec!r}")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise AgentInputError(
            f"--env {spec!r}: cannot import {name} from {module} ({exc})"
        ) from None
    if not (isinstance(cls, type) and issubclass(cls, gym.Env)):
        raise AgentInputError(f"--env {spec!r} is not a gymnasium.Env subclass, got {cls!r}")
    return cls


def user_target(
    plant_file: str | Path,
    env: str,
    *,
    dt: float | None = None,
    u_max: float | None = None,
    action_scale: float | None = None,
    output_index: int | None = None,
    certificate: str | Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> Target:
    """A user's own env (``safe-exo verify --plant FILE.toml --env MODULE:CLASS``).

    The env is built as ``CLASS(**env_kwargs)`` and needs nothing from the shields. The shield
    assumes the plant file's plant; the rest comes from the env's ``shield_interface()`` when it
    has one, else from the pieces passed here (``dt`` defaulting to the env's ``dt`` attribute,
    ``u_max`` to the plant file's, ``u = action`` and ``y = obs[0]``); a piece passed here
    replaces the interface's. Violations are counted through ``info["cost"]`` (and
    ``info["violations"]["actuator"]`` when present); ``B̂ ≥ B`` and ``‖x‖_c`` are checked only
    when the env reports its true state in ``info["privileged"]["x"]`` (the plant's canonical
    coordinates). Its own draws set the true plant and the start (no reset options), and the
    policies are those that read only the output (no tracker).

    :param plant_file: the plant's TOML file (:mod:`shields.problem`): the box the shield
        assumes.
    :param env: ``MODULE:CLASS`` of the env.
    :param dt: control period (s); None: the interface's or the env's ``dt`` attribute.
    :param u_max: actuator limit; None: the interface's or the plant file's.
    :param action_scale: ``u = action_scale · action``; None: the interface's map or 1.
    :param output_index: ``y = obs[output_index]``; None: the interface's map or 0.
    :param certificate: a certificate file; None synthesizes one from the plant file.
    :param env_kwargs: keyword arguments of ``CLASS`` (``--env-kwargs`` JSON).
    """
    problem = load_problem(plant_file)
    cls = _env_class(env)
    kwargs = dict(env_kwargs or {})
    try:
        probe = cls(**kwargs)
    except TypeError as exc:
        raise AgentInputError(f"--env {env!r} with --env-kwargs {kwargs!r}: {exc}") from None
    provider = getattr(probe.unwrapped, "shield_interface", None)
    interface = provider() if callable(provider) else None
    pieces: dict[str, Any] = {
        "certificate": synthesize(problem)
        if certificate is None
        else Certificate.load(certificate),
        "plant": problem.plant,
    }
    if dt is not None:
        pieces["dt"] = float(dt)
    if u_max is not None:
        pieces["u_max"] = float(u_max)
    if action_scale is not None:
        pieces["action_map"] = LinearActionMap(float(action_scale))
    if output_index is not None:
        pieces["output_map"] = ObsOutputMap(index=int(output_index))
    if interface is not None:
        pieces["interface"] = interface
        index = int(
            getattr(interface.output_map, "index", 0) if output_index is None else output_index
        )
    else:
        if dt is None:
            dt = getattr(probe, "dt", None)
            if dt is None:
                raise AgentInputError(
                    f"--env {env!r} has no dt attribute and no shield_interface(): pass --dt"
                )
            pieces["dt"] = float(dt)
        pieces.setdefault("u_max", problem.spec.u_max)
        pieces.setdefault("action_map", LinearActionMap(1.0))
        pieces.setdefault("output_map", ObsOutputMap(index=0))
        index = int(pieces["output_map"].index)
    probe.close()

    def make(reference: str, dt: float | None, steps: int, num_envs: int) -> VectorEnv:
        return sync_vector_env(lambda: gym.wrappers.TimeLimit(cls(**kwargs), steps), num_envs)

    def shield(venv: VectorEnv, **settings: Any) -> VectorBarrierShield:
        return VectorBarrierShield(venv, **pieces, **settings)

    return Target(
        name=env,
        make_vec_env=make,
        make_shield=shield,
        parameters=(ParamCase("env's draw", lambda rng: {}),),
        references=("env's",),
        feedforward=0.0,
        episodes=20,
        starts=("rest",),
        policies=tuple(p for p in POLICIES if p != "tracker"),
        output_index=index,
    )


TARGETS: dict[str, Callable[[], Target]] = {"exo": _exo_target, "third-order": _third_order_target}
