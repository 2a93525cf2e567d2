"""Verification targets: an env factory, its shield and samplers of the true parameters.

Two are built in: ``exo`` (``SafeExo-v0`` behind ``BarrierShield(env)``, configured from the
env's own shield interface) and ``third-order`` (the README's "shield your own env" example,
loaded from ``examples/`` and shielded with every piece passed explicitly). Another plant
plugs into :func:`agents.verify.run_verify` as one more :class:`Target`.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

from shields import BarrierShield, LinearActionMap, ObsOutputMap, load_problem
from shields.errors import ShieldConfigError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


# -- targets -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamCase:
    """A way to pick the true plant: ``sample(rng)`` returns its ``reset`` options."""

    label: str
    sample: Callable[[np.random.Generator], dict[str, Any]]


@dataclass(frozen=True)
class Target:
    """What ``verify`` runs on.

    :param name: label. :param make_env: ``(reference, dt, steps) -> env`` (``dt`` None: default).
    :param make_shield: ``env -> BarrierShield``.
    :param parameters: the true-plant cases (vertices and interior).
    :param references: ``(default, paper-like)`` reference names of the env.
    :param feedforward: the tracker's action per unit of observed reference (inverse DC gain).
    :param episodes: default episodes per scenario.
    """

    name: str
    make_env: Callable[[str, float | None, int], gym.Env]
    make_shield: Callable[[gym.Env], BarrierShield]
    parameters: tuple[ParamCase, ...]
    references: tuple[str, str]
    feedforward: float
    episodes: int


def _exo_env(reference: str, dt: float | None, steps: int) -> gym.Env:
    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    kwargs: dict[str, Any] = {"reference": reference, "max_episode_steps": steps}
    if dt is not None:
        kwargs["dt"] = dt
    return gym.make("SafeExo-v0", disable_env_checker=True, **kwargs)


def _exo_target() -> Target:
    return Target(
        name="exo",
        make_env=_exo_env,
        make_shield=BarrierShield,
        parameters=(
            ParamCase("kh=4", lambda rng: {"kh": 4.0}),
            ParamCase("kh=12", lambda rng: {"kh": 12.0}),
            ParamCase("kh~U(4,12)", lambda rng: {"kh": float(rng.uniform(4.0, 12.0))}),
        ),
        references=("multisine", "paper"),
        feedforward=1.0 / 1.2,  # y_max / ū at DC gain 1
        episodes=20,
    )


@cache
def third_order_module() -> ModuleType:
    """``examples/third_order_env.py``, loaded by path (the examples are not a package)."""
    path = EXAMPLES / "third_order_env.py"
    spec = importlib.util.spec_from_file_location("third_order_env", path)
    if spec is None or spec.loader is None:
        raise ShieldConfigError(f"cannot load the example env from {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def third_order_shield(env: gym.Env) -> BarrierShield:
    """The README's "shield your own env": every piece passed explicitly."""
    return BarrierShield(
        env,
        certificate=EXAMPLES / "third_order_certificate.json",
        plant=load_problem(EXAMPLES / "third_order.toml").plant,
        dt=env.unwrapped.dt,
        u_max=1.0,
        action_map=LinearActionMap(1.0),
        output_map=ObsOutputMap(index=0),
    )


def _third_order_target() -> Target:
    def make(reference: str, dt: float | None, steps: int) -> gym.Env:
        kwargs: dict[str, Any] = {"reference": reference, "max_episode_steps": steps}
        if dt is not None:
            kwargs["dt"] = dt
        return third_order_module().ThirdOrderEnv(**kwargs)

    box = load_problem(EXAMPLES / "third_order.toml").plant
    lo_a, hi_a = box.a.min(axis=0), box.a.max(axis=0)
    lo_b, hi_b = box.b.min(axis=0), box.b.max(axis=0)

    def corner(rng: np.random.Generator) -> dict[str, Any]:
        i = int(rng.integers(box.n_vertices))
        return {"a": box.a[i].copy(), "b": box.b[i].copy()}

    return Target(
        name="third-order",
        make_env=make,
        make_shield=third_order_shield,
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


TARGETS: dict[str, Callable[[], Target]] = {"exo": _exo_target, "third-order": _third_order_target}
