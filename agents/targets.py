"""Verification targets: a vector-env factory, its shield and samplers of the true parameters.

Two are built in: ``exo`` (``SafeExo-v0``'s native vector env behind
``VectorBarrierShield(venv)``, configured from the env's own shield interface) and
``third-order`` (the README's "shield your own env" example, :mod:`agents.examples.third_order`,
as a :class:`gymnasium.vector.SyncVectorEnv` of single envs, shielded with every piece passed
explicitly). Another plant plugs into :func:`agents.verify.run_verify` as one more
:class:`Target`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import SyncVectorEnv, VectorEnv

from agents.examples import third_order
from shields import BarrierShield, LinearActionMap, ObsOutputMap, VectorBarrierShield, load_problem
from shields.problem import PAPER_KH_RANGE, PAPER_U_MAX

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
    """

    name: str
    make_vec_env: Callable[[str, float | None, int, int], VectorEnv]
    make_shield: Callable[[VectorEnv], VectorBarrierShield]
    parameters: tuple[ParamCase, ...]
    references: tuple[str, ...]
    feedforward: float
    episodes: int
    starts: tuple[str, ...] = STARTS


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


def stack_options(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray] | None:
    """Per-episode reset options as one batched dict (every row must have the same keys).

    :param rows: one options dict per sub-env.
    """
    keys = set(rows[0]) if rows else set()
    if any(set(r) != keys for r in rows):
        raise ValueError(f"every episode of a batch needs the same option keys, got {rows!r}")
    if not keys:
        return None
    return {k: np.stack([np.asarray(r[k], dtype=float) for r in rows]) for k in sorted(keys)}


TARGETS: dict[str, Callable[[], Target]] = {"exo": _exo_target, "third-order": _third_order_target}
