"""The keyword arguments of ``stable_baselines3.PPO`` from an rl-baselines3-zoo style YAML
block: learning-rate and clip-range schedules and the ``policy_kwargs`` string (re-exported by
:mod:`agents.training.config`)."""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from agents.errors import AgentInputError


@dataclass(frozen=True)
class LinearSchedule:
    """rl-baselines3-zoo's ``lin_<value>``: ``value`` times SB3's ``progress_remaining``
    (1 at the start of training, 0 at its end).

    :param initial: the value at the start.
    """

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        """The value at ``progress_remaining``.

        :param progress_remaining: SB3's, from 1 at the start of training to 0 at its end.
        :return: ``initial · progress_remaining``.
        """
        return self.initial * progress_remaining


def ppo_arguments(hyperparams: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """The policy and the keyword arguments of ``stable_baselines3.PPO`` for a run's
    hyperparameters: a ``learning_rate`` or ``clip_range`` given as ``"lin_<value>"`` becomes
    a :class:`LinearSchedule`.

    :param hyperparams: :attr:`RunConfig.hyperparams`.
    :raises AgentInputError: for a schedule string that is not ``lin_<positive float>``.
    """
    kwargs = dict(hyperparams)
    policy = kwargs.pop("policy")
    for key in ("learning_rate", "clip_range"):
        value = kwargs.get(key)
        if isinstance(value, str):
            number = value.removeprefix("lin_")
            try:
                initial = float(number) if number != value else math.nan
            except ValueError:
                initial = math.nan
            if not (math.isfinite(initial) and initial > 0.0):
                raise AgentInputError(
                    f"hyperparams {key}: expected a number or 'lin_<value>' (value > 0), got "
                    f"{value!r}"
                )
            kwargs[key] = LinearSchedule(initial)
    return policy, kwargs


def parse_policy_kwargs(text: str) -> dict[str, Any]:
    """Parse an rl-zoo ``policy_kwargs`` string such as ``"dict(net_arch=[64, 64])"``.

    Only literals, ``dict(...)`` calls and ``nn.<Activation>`` names are accepted (no eval).

    :param text: the Python expression of a dict.
    :return: the dict, with ``nn.<Name>`` replaced by the ``torch.nn`` class.
    :raises AgentInputError: for any other expression.
    """
    import torch.nn as nn

    def convert(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.List | ast.Tuple):
            return [convert(e) for e in node.elts]
        if isinstance(node, ast.Dict):
            return {convert(k): convert(v) for k, v in zip(node.keys, node.values, strict=True)}
        is_call = isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        if is_call and node.func.id == "dict":
            if node.args:
                raise AgentInputError(f"policy_kwargs: dict() takes keywords only, got {text!r}")
            return {kw.arg: convert(kw.value) for kw in node.keywords}
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            if node.value.id == "nn" and isinstance(getattr(nn, node.attr, None), type):
                return getattr(nn, node.attr)
        raise AgentInputError(
            f"policy_kwargs: unsupported expression {ast.unparse(node)!r} in {text!r}; expected "
            "literals, dict(...) and nn.<Module> names"
        )

    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise AgentInputError(f"policy_kwargs: not a Python expression: {text!r}") from exc
    value = convert(tree.body)
    if not isinstance(value, dict):
        raise AgentInputError(f"policy_kwargs must be a dict expression, got {text!r}")
    return value
