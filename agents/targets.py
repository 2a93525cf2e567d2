"""Verification targets: a vector-env factory, its shield and samplers of the true parameters.

Two are built in: ``exo`` (``SafeExo-v0``'s native vector env behind
``VectorBarrierShield(venv)``, configured from the env's own shield interface) and
``third-order`` (the README's "shield your own env" example, :mod:`agents.examples.third_order`,
as a :class:`gymnasium.vector.SyncVectorEnv` of single envs, shielded with every piece passed
explicitly). Another plant plugs into :func:`agents.verify.run_verify` as one more
:class:`Target`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import SyncVectorEnv, VectorEnv

from agents.errors import AgentInputError
from agents.examples import third_order
from agents.verify_policies import POLICIES
from safe_exo_env.exo import PAPER_KH_RANGE, PAPER_U_MAX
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


@dataclass(frozen=True)
class ParamCase:
    """A way to pick the true plant: ``sample(rng)`` returns one episode's ``reset`` options."""

    label: str
    sample: Callable[[np.random.Generator], dict[str, Any]]


@dataclass(frozen=True)
class Target:
    """What ``verify`` runs on.

    :param name: label.
    :param make_vec_env: ``(reference, dt, steps, num_envs) -> VectorEnv`` (``dt`` None: the
        env's default); its ``reset(seed=[...], options={key: array (num_envs, ...)})`` takes
        one seed and one row of every option per sub-env.
    :param make_shield: ``venv -> VectorBarrierShield``.
    :param parameters: the true-plant cases (vertices and interior).
    :param references: reference names of the env, the default first; the tracker runs on all.
    :param feedforward: the tracker's action per unit of observed reference (inverse DC gain).
    :param episodes: default episodes per scenario.
    :param starts: the starts the env supports (``"inside"`` needs a ``"state"`` option).
    :param policies: the policies that make sense on it (the tracker needs the reference in
        the observation).
    :param output_index: where the observation holds the output ``y``.
    """

    name: str
    make_vec_env: Callable[[str, float | None, int, int], VectorEnv]
    make_shield: Callable[[VectorEnv], VectorBarrierShield]
    parameters: tuple[ParamCase, ...]
    references: tuple[str, ...]
    feedforward: float
    episodes: int
    starts: tuple[str, ...] = STARTS
    policies: tuple[str, ...] = POLICIES
    output_index: int = 0


class RowOptions(gym.Wrapper):
    """Lets a sub-env of a :class:`SyncVectorEnv` take its own row of batched reset options.

    ``SyncVectorEnv`` hands the same ``options`` to every sub-env; this wrapper of sub-env
    ``index`` keeps ``{key: value[index]}``.

    :param env: the single env.
    :param index: its position in the vector env.
    """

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


def _exo_vec_env(reference: str, dt: float | None, steps: int, num_envs: int) -> VectorEnv:
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    kwargs: dict[str, Any] = {"reference": reference, "max_episode_steps": steps}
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
        ),
        references=("multisine", "paper"),
        feedforward=1.0 / PAPER_U_MAX,  # y_max / ū at DC gain 1 (the env's y_max is 1)
        episodes=20,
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


def third_order_vector_shield(venv: VectorEnv) -> VectorBarrierShield:
    """:func:`third_order_shield` for a vector env of the example.

    :param venv: a vector env of :class:`~agents.examples.third_order.ThirdOrderEnv`.
    """
    return VectorBarrierShield(venv, **_third_order_pieces(venv.get_attr("dt")[0]))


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
    action_scale: float = 1.0,
    output_index: int = 0,
    certificate: str | Path | None = None,
) -> Target:
    """A user's own env (``safe-exo verify --plant FILE.toml --env MODULE:CLASS``).

    The env is built as ``CLASS()`` and needs nothing from the shields; it must report
    ``info["privileged"]["x"]`` (the true state, for the evaluation only) and ``info["cost"]``.
    Its own draws set the true plant and the start (no reset options), and the policies are
    those that read only the output (no tracker).

    :param plant_file: the plant's TOML file (:mod:`shields.problem`): the box the shield
        assumes.
    :param env: ``MODULE:CLASS`` of the env.
    :param dt: control period (s); None reads the env's ``dt`` attribute.
    :param u_max: actuator limit; None takes the plant file's.
    :param action_scale: ``u = action_scale · action``.
    :param output_index: ``y = obs[output_index]``.
    :param certificate: a certificate file; None synthesizes one from the plant file.
    """
    problem = load_problem(plant_file)
    cls = _env_class(env)
    if dt is None:
        dt = getattr(cls(), "dt", None)
        if dt is None:
            raise AgentInputError(f"--env {env!r} has no dt attribute: pass --dt")
    cert = synthesize(problem) if certificate is None else Certificate.load(certificate)
    pieces = {
        "certificate": cert,
        "plant": problem.plant,
        "dt": float(dt),
        "u_max": problem.spec.u_max if u_max is None else float(u_max),
        "action_map": LinearActionMap(float(action_scale)),
        "output_map": ObsOutputMap(index=int(output_index)),
    }

    def make(reference: str, dt: float | None, steps: int, num_envs: int) -> VectorEnv:
        return sync_vector_env(lambda: gym.wrappers.TimeLimit(cls(), steps), num_envs)

    return Target(
        name=env,
        make_vec_env=make,
        make_shield=lambda venv: VectorBarrierShield(venv, **pieces),
        parameters=(ParamCase("env's draw", lambda rng: {}),),
        references=("env's",),
        feedforward=0.0,
        episodes=20,
        starts=("rest",),
        policies=tuple(p for p in POLICIES if p != "tracker"),
        output_index=int(output_index),
    )


TARGETS: dict[str, Callable[[], Target]] = {"exo": _exo_target, "third-order": _third_order_target}
