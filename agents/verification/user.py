"""A user's own env as a verification target (``safe-exo verify --plant FILE --env
MODULE:CLASS``): the class found like ``python -m`` finds a module, and the shield's pieces
taken from the env's ``shield_interface()``, from the options, or derived where the env's
spaces leave one answer, never guessed.
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv

from agents.errors import AgentInputError
from agents.verification.policies import POLICIES
from agents.verification.targets import ParamCase, Target, sync_vector_env
from shields import (
    Certificate,
    LinearActionMap,
    ObsOutputMap,
    VectorBarrierShield,
    load_problem,
    synthesize,
)


def _env_class(spec: str) -> type[gym.Env]:
    """The class named by ``MODULE:CLASS`` (``--env``).

    Like ``python -m`` and uvicorn, the working directory is on the path for this import, so a
    module in the current folder is found without ``PYTHONPATH=.``.
    """
    module, sep, name = spec.partition(":")
    if not (sep and module and name):
        raise AgentInputError(f"--env must be MODULE:CLASS, got {spec!r}")
    cwd = os.getcwd()
    added = cwd not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise AgentInputError(
            f"--env {spec!r}: cannot import {name} from {module} ({exc}; the current folder "
            f"{cwd} and PYTHONPATH are searched)"
        ) from None
    finally:
        if added:
            sys.path.remove(cwd)
    if not (isinstance(cls, type) and issubclass(cls, gym.Env)):
        raise AgentInputError(f"--env {spec!r} is not a gymnasium.Env subclass, got {cls!r}")
    return cls


@dataclass(frozen=True)
class UserMaps:
    """How a user's env without ``shield_interface()`` maps actions and observations.

    :param action_scale: ``u = action_scale · action``.
    :param output_index: ``y = obs[output_index]``.
    :param notes: what was derived rather than passed, for the user to read.
    """

    action_scale: float | None
    output_index: int | None
    notes: tuple[str, ...] = ()


def _symmetric_1d_box(space: Any) -> float | None:
    """``h`` of a finite one-entry ``Box([-h], [h])``, else None."""
    if not isinstance(space, gym.spaces.Box) or space.shape != (1,):
        return None
    low, high = float(space.low[0]), float(space.high[0])
    return high if np.isfinite(high) and high > 0.0 and low == -high else None


def resolve_user_maps(
    env: str,
    probe: gym.Env,
    u_max: float,
    action_scale: float | None,
    output_index: int | None,
) -> UserMaps:
    """The action and output maps of a user's env that has no ``shield_interface()``.

    Nothing is guessed: a piece not passed is derived only where the env's spaces leave one
    answer, and said so. The action scale is ``u_max / h`` for a one-entry action box
    ``[-h, h]`` (the box spans the actuator's ``±u_max``); the output index is 0 for a
    one-entry observation. Otherwise the piece is refused, naming the options.

    :param env: ``MODULE:CLASS`` of the env (for the messages).
    :param probe: an instance of the env.
    :param u_max: the actuator limit the shield assumes.
    :param action_scale: ``--action-scale`` (None: derive it or refuse).
    :param output_index: ``--output-index`` (None: derive it or refuse).
    :return: the maps and the notes on what was derived.
    :raises AgentInputError: if a piece can be neither derived nor was passed.
    """
    notes: list[str] = []
    missing: list[str] = []
    if action_scale is None:
        h = _symmetric_1d_box(probe.action_space)
        if h is None:
            missing.append(
                f"--action-scale (u = scale·action; the action space {probe.action_space} is "
                "not one entry [-h, h], so the scale cannot be read from it)"
            )
        else:
            action_scale = u_max / h
            notes.append(
                f"--action-scale {action_scale:g} derived: u_max = {u_max:g} over the env's "
                f"action box [-{h:g}, {h:g}], i.e. the box spans the actuator's ±u_max; pass "
                "--action-scale if the env maps actions otherwise"
            )
    if output_index is None:
        space = probe.observation_space
        if getattr(space, "shape", None) == (1,):
            output_index = 0
        else:
            missing.append(
                f"--output-index (y = obs[index]; the observation space {space} has more than "
                "one entry)"
            )
    if missing:
        raise AgentInputError(
            f"--env {env!r} has no shield_interface(), and the shield must not guess how it "
            f"maps actions and observations: pass {' and '.join(missing)}. The other pieces "
            "are --u-max (default: the plant file's u_max) and --dt (default: the env's dt "
            "attribute)"
        )
    return UserMaps(action_scale, output_index, tuple(notes))


def _probe(env: str, kwargs: dict[str, Any]) -> tuple[type[gym.Env], gym.Env, Any]:
    """The env's class, an instance, and its ``shield_interface()`` (None if it has none)."""
    cls = _env_class(env)
    try:
        probe = cls(**kwargs)
    except TypeError as exc:
        raise AgentInputError(f"--env {env!r} with --env-kwargs {kwargs!r}: {exc}") from None
    provider = getattr(probe.unwrapped, "shield_interface", None)
    return cls, probe, provider() if callable(provider) else None


def user_maps(
    plant_file: str | Path,
    env: str,
    *,
    u_max: float | None = None,
    action_scale: float | None = None,
    output_index: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> UserMaps | None:
    """What :func:`user_target` will take for the maps, before any work (the CLI prints the
    notes once, then hands the resolved maps to every worker).

    :param plant_file: the plant's TOML file (its ``u_max`` is the default of ``u_max``).
    :param env: ``MODULE:CLASS`` of the env.
    :param u_max: ``--u-max`` (None: the plant file's).
    :param action_scale: ``--action-scale``.
    :param output_index: ``--output-index``.
    :param env_kwargs: keyword arguments of ``CLASS``.
    :return: the resolved maps, or None if the env has a ``shield_interface()``.
    :raises AgentInputError: as :func:`resolve_user_maps`.
    """
    _, probe, interface = _probe(env, dict(env_kwargs or {}))
    try:
        if interface is not None:
            return None
        limit = load_problem(plant_file).spec.u_max if u_max is None else u_max
        return resolve_user_maps(env, probe, limit, action_scale, output_index)
    finally:
        probe.close()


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
    ``u_max`` to the plant file's, the maps from :func:`resolve_user_maps`); a piece passed here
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
    :param action_scale: ``u = action_scale · action``; None: the interface's map, else
        derived where the env's action box allows (:func:`resolve_user_maps`), else refused.
    :param output_index: ``y = obs[output_index]``; None: the interface's map, else 0 for a
        one-entry observation, else refused.
    :param certificate: a certificate file; None synthesizes one from the plant file.
    :param env_kwargs: keyword arguments of ``CLASS`` (``--env-kwargs`` JSON).
    :raises AgentInputError: when the env cannot be built or a piece of its interface can be
        neither derived nor was passed.
    """
    problem = load_problem(plant_file)
    kwargs = dict(env_kwargs or {})
    cls, probe, interface = _probe(env, kwargs)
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
    if interface is None:
        maps = resolve_user_maps(
            env, probe, problem.spec.u_max if u_max is None else u_max, action_scale, output_index
        )
        action_scale, output_index = maps.action_scale, maps.output_index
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
