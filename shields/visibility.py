"""What a shield can see of the env it is handed: the wrappers, the sub-envs, the declaration.

An env's ``shield_interface()`` describes its own actions, observations and start. The shield
can rely on it only if everything between the shield and that declaration passes those
through unchanged, and only if the declaration belongs to the env that actually steps:

- **wrappers** are trusted by their class's own methods, not by their base class: a wrapper
  is transparent when every method through which actions, observations or the start pass
  (:data:`PASS_METHODS`) is the very function of an allow-listed class
  (:data:`TRANSPARENT_WRAPPERS`), or of the class that declares ``shield_transparent = True``
  in its own body; a subclass that overrides one of them is not trusted, and neither is an
  instance that replaces one or changes a space;
- **sub-envs** of a ``SyncVectorEnv`` are each checked; an ``AsyncVectorEnv``'s wrappers run
  in other processes, where the shield cannot see them;
- **an env the shield cannot see into**: one that forwards attribute lookups
  (``__getattr__``), whose ``shield_interface`` is another object's, or that holds another
  env without being a Gymnasium wrapper (an adapter that may rescale what it forwards).

Nothing here reads the interface itself: :mod:`shields.interface` does, with these answers.
"""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium as gym

from shields.errors import ShieldConfigError

#: Wrappers that change neither actions, observations nor the episode's start, so an interface
#: read from ``env.unwrapped`` still describes what passes through them.
TRANSPARENT_WRAPPERS: tuple[type, ...] = (
    gym.wrappers.TimeLimit,
    gym.wrappers.OrderEnforcing,
    gym.wrappers.PassiveEnvChecker,
    gym.wrappers.RecordEpisodeStatistics,
    gym.wrappers.vector.RecordEpisodeStatistics,
)

#: The methods and properties through which a wrapper can change actions, observations, the
#: start or the spaces: a trusted wrapper class must use its trusted class's own.
PASS_METHODS: tuple[str, ...] = (
    "step",
    "reset",
    "action",
    "reverse_action",
    "actions",
    "observation",
    "observations",
    "action_space",
    "observation_space",
    "single_action_space",
    "single_observation_space",
    "__getattr__",
)

_SPACES = ("action_space", "observation_space", "single_action_space", "single_observation_space")

#: Wrappers refused below the shield for a reason of their own, and what to do instead.
_REFUSED = {
    gym.wrappers.vector.DictInfoToList: (
        "turns the vector env's info dict into a list of per-env dicts, where the shield "
        "cannot put info['shield']; apply it above the shield: "
        "DictInfoToList(VectorBarrierShield(env))"
    ),
}


def trusted_class(cls: type) -> type | None:
    """The class whose transparency ``cls`` inherits unchanged, or None.

    That is an allow-listed class (:data:`TRANSPARENT_WRAPPERS`) or a class that sets
    ``shield_transparent = True`` in its own body, of which ``cls`` is a subclass that
    overrides none of :data:`PASS_METHODS`.

    :param cls: a wrapper class.
    """
    declaring = [c for c in cls.__mro__ if vars(c).get("shield_transparent") is True]
    for base in (*declaring, *TRANSPARENT_WRAPPERS):
        if issubclass(cls, base) and all(
            getattr(cls, name, None) is getattr(base, name, None) for name in PASS_METHODS
        ):
            return base
    return None


def _instance_change(layer: Any) -> str | None:
    """Why an instance of a trusted class still is not transparent, or None."""
    replaced = [name for name in PASS_METHODS if name in vars(layer)]
    if replaced:
        return f"its instance replaces {', '.join(replaced)}"
    for name in _SPACES:
        if hasattr(layer.env, name) and getattr(layer, name) != getattr(layer.env, name):
            return f"its {name} differs from the wrapped env's"
    return None


def wrapper_problem(layer: Any) -> str | None:
    """Why the wrapper ``layer`` may change what passes through it, or None if it does not.

    :param layer: a Gymnasium (vector) wrapper.
    """
    cls = type(layer)
    for refused, why in _REFUSED.items():
        if isinstance(layer, refused):
            return f"{cls.__name__} {why}"
    if trusted_class(cls) is None:
        if any(vars(c).get("shield_transparent") is True for c in cls.__mro__):
            return (
                f"{cls.__name__} overrides a method of its shield_transparent base class "
                f"(one of {', '.join(PASS_METHODS)}), so its promise does not cover it"
            )
        return f"{cls.__name__} may change actions, observations or the start"
    why = _instance_change(layer)
    return None if why is None else f"{cls.__name__} is trusted by its class, but {why}"


def check_wrappers(env: Any) -> None:
    """Refuse wrappers between the shield and ``env.unwrapped`` that may change what passes.

    A wrapper that changes actions, observations or the episode's start would make the shield
    send actions in one space, read outputs in another, or assume a start the env does not
    make, which voids the guarantee. "Transparent" means: passes actions, observations AND
    the start through unchanged (see the module docstring for how a class earns that).

    :param env: the env (or vector env) handed to the shield.
    :raises ShieldConfigError: naming the first wrapper that is not transparent.
    """
    layer = env
    while hasattr(layer, "env") and layer is not layer.unwrapped:
        why = wrapper_problem(layer)
        if why is not None:
            raise ShieldConfigError(
                f"{type(layer).__name__} sits between the shield and "
                f"{type(layer.unwrapped).__name__}: {why}, so the control interface the env "
                "declares no longer describes what the shield sees. Shield the env first and "
                f"wrap the shield (e.g. {type(layer).__name__}(BarrierShield(env))), or pass "
                "interface= (or both action_map= and output_map=) for the wrapped spaces "
                "explicitly; a wrapper that passes actions, observations AND the episode's "
                "start through unchanged may set shield_transparent = True in its class"
            )
        layer = layer.env


def opaque_reason(base: Any) -> str | None:
    """Why the shield cannot see into ``base`` (an ``env.unwrapped``), or None if it can.

    :param base: the innermost env the shield reaches through ``unwrapped``.
    """
    cls = type(base)
    if getattr(cls, "__getattr__", None) is not None and not isinstance(base, gym.Wrapper):
        return f"{cls.__name__} forwards attribute lookups (__getattr__) to another object"
    try:
        provider = inspect.getattr_static(base, "shield_interface")
    except AttributeError:
        provider = None
    owner = getattr(base.shield_interface, "__self__", None) if provider is not None else base
    if "shield_interface" in vars(base) and owner is not base:
        name = type(owner).__name__ if owner is not None else "another object"
        return f"{cls.__name__}'s shield_interface is {name}'s, not its own"
    held = [
        f"{key} ({type(value).__name__})"
        for key, value in vars(base).items()
        if isinstance(value, gym.Env | gym.vector.VectorEnv) and value is not base
    ]
    if held and not isinstance(base, gym.vector.SyncVectorEnv):
        return (
            f"{cls.__name__} holds another env in {', '.join(held)} without being a "
            "Gymnasium wrapper, and may change what it forwards"
        )
    return None


def sub_envs(base: Any) -> list[Any] | None:
    """The sub-envs the shield can inspect: a ``SyncVectorEnv``'s ``envs``; None otherwise.

    :param base: a vector env's ``unwrapped``.
    """
    subs = getattr(base, "envs", None)
    if hasattr(base, "num_envs") and isinstance(subs, list | tuple):
        return list(subs)
    return None


def runs_elsewhere(base: Any) -> bool:
    """A vector env of sub-envs the shield cannot inspect (an ``AsyncVectorEnv``): it can only
    ``call`` them.

    :param base: a vector env's ``unwrapped``.
    """
    return (
        hasattr(base, "num_envs")
        and sub_envs(base) is None
        and callable(getattr(base, "call", None))
        and not callable(getattr(base, "shield_interface", None))
    )
