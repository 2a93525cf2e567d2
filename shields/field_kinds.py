"""Checking a settings dataclass's fields against the types its annotations declare.

A frozen settings class (such as :class:`shields.configure.ShieldSettings`) declares the type
of every field once, in its annotations. :func:`check_field_kinds` holds each field to the
type declared there, so that a string or a list where a number belongs is refused when the
settings are made, with a named error naming the field, the value and the type expected,
instead of failing later with a ``TypeError`` from deep inside. Only fields of one plain type
are checked (``float``, ``int``, ``bool``, ``str`` or a class, each optionally ``| None``);
a field declared ``Any``, as a generic (``tuple[str, ...]``) or as a union of several types
is left to its own validator, as are the ranges of every field, and a field not given to the
constructor (``init=False``) is not checked.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import types
import typing
from typing import Any

import numpy as np


@functools.cache
def field_kinds(cls: type) -> dict[str, tuple[type, bool]]:
    """The fields of the dataclass ``cls`` declared as one plain type, read once from its
    annotations.

    :param cls: a dataclass.
    :return: ``name -> (type, None allowed)``.
    """
    hints = typing.get_type_hints(cls)
    kinds = {}
    for field in dataclasses.fields(cls):
        if not field.init:  # derived in __post_init__, not given
            continue
        hint = hints[field.name]
        args = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
        plain = [a for a in args if a is not type(None)]
        if len(plain) == 1 and isinstance(plain[0], type) and plain[0] is not Any:
            kinds[field.name] = (plain[0], len(plain) < len(args))
    return kinds


def check_kind(name: str, value: Any, kind: type, optional: bool, error: type[Exception]) -> None:
    """Refuse a ``value`` that is not of type ``kind``: for ``float`` any real number but a
    bool, for ``int`` any integer but a bool (numpy's included), for ``bool`` a Python or
    numpy bool; None too where ``optional``.

    :param name: the field's name, for the message.
    :param value: the value given.
    :param kind: the declared type.
    :param optional: whether None is allowed.
    :param error: the exception class to raise.
    :raises Exception: ``error``, naming the field, the value and the type expected.
    """
    if value is None and optional:
        return
    flag = isinstance(value, bool | np.bool_)
    if kind is float:
        ok, what = isinstance(value, numbers.Real) and not flag, "a real number"
    elif kind is int:
        ok, what = isinstance(value, numbers.Integral) and not flag, "an integer"
    elif kind is bool:
        ok, what = flag, "True or False"
    else:
        ok, what = isinstance(value, kind), f"an instance of {kind.__name__}"
    if not ok:
        raise error(
            f"{name} must be {what}{' or None' if optional else ''}, got {value!r} "
            f"({type(value).__name__})"
        )


def check_field_kinds(settings: Any, error: type[Exception]) -> None:
    """Hold every field of the dataclass instance ``settings`` of one plain declared type to
    that type (:func:`check_kind`).

    :param settings: a dataclass instance.
    :param error: the exception class to raise.
    :raises Exception: ``error``, for the first field of another type.
    """
    for name, (kind, optional) in field_kinds(type(settings)).items():
        check_kind(name, getattr(settings, name), kind, optional, error)
