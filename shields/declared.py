"""Comparing what each (sub-)env declares of itself with the interface its shield will use.

The declarations are read as they are (:func:`shields.interface.read_declarations`): each
(sub-)env's ``shield_interface()`` and its own ``dt`` attribute. A shield's interface may
be more conservative than a declaration (a wider plant polytope, a lower actuator limit, no
claim of a start at rest), never less: :func:`conflict` says where it would be, and
:func:`all_limits` keeps every declared limit, so that the certificate must cover them all.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Declaration:
    """What one (sub-)env says of itself, read as it is.

    :param label: ``"the env"`` or ``"sub-env i"``, for messages.
    :param interface: its ``shield_interface()``, or None when it declares none.
    :param dt: its own ``dt`` attribute (the period it steps at), or None.
    """

    label: str
    interface: Any
    dt: float | None


def conflict(candidate: Any, decl: Declaration) -> str | None:
    """Why the interface ``candidate`` cannot describe a (sub-)env that declares ``decl``.

    :param candidate: the :class:`shields.interface.ControlInterface` the shield would use.
    :param decl: what the (sub-)env declares.
    :return: the reason, naming the (sub-)env and the piece, or None when it can.
    """
    periods = [("dt attribute", decl.dt)]
    own = decl.interface
    if own is not None:
        periods.append(("control interface", own.dt))
    for where, dt in periods:
        if isinstance(dt, numbers.Real) and not math.isclose(candidate.dt, dt, rel_tol=1e-12):
            return (
                f"the shield would use dt={candidate.dt!r} but {decl.label}'s {where} says the "
                f"control period is {dt!r} s: a shield told another period than the env's is "
                "not sound; use the env's period (its own shield_interface())"
            )
    if own is None:
        return None
    if not candidate.plant.same_polytope(own.plant) and not all(
        candidate.plant.contains(a, b) for a, b in zip(own.plant.a, own.plant.b, strict=True)
    ):
        return (
            f"{decl.label} declares the plant polytope '{own.plant.name}' (a = "
            f"{own.plant.a.tolist()}, b = {own.plant.b.tolist()}), which the shield's plant "
            f"'{candidate.plant.name}' does not contain; pass a plant that contains it"
        )
    if candidate.u_max > own.u_max * (1.0 + 1e-12):
        return (
            f"the shield would use u_max={candidate.u_max!r} but {decl.label}'s actuator "
            f"limit is u_max={own.u_max!r}; pass u_max <= {own.u_max!r}"
        )
    if candidate.starts_at_rest and not own.starts_at_rest:
        return (
            f"the shield would assume that every episode starts at rest but {decl.label} does "
            "not declare it; drop starts_at_rest (or pass eps0_bound=)"
        )
    if own.reset_state_key is not None and candidate.reset_state_key != own.reset_state_key:
        return (
            f"{decl.label} sets its start through reset(options={{{own.reset_state_key!r}: "
            f"x0}}) but the shield would read reset_state_key={candidate.reset_state_key!r}, "
            "so it would not see the starts it must bound; use the env's reset_state_key"
        )
    return None


def all_limits(candidate: Any, decls: list[Declaration]) -> np.ndarray | None:
    """Every limit row of the candidate and of every declaration, each once (None: none).

    :param candidate: the interface the shield would use.
    :param decls: the declarations read from the env.
    """
    rows = [r for r in [candidate.limits] + [d.interface.limits for d in decls if d.interface]]
    rows = [r for r in rows if r is not None]
    if not rows:
        return None
    stacked = np.vstack(rows)
    _, first = np.unique(stacked, axis=0, return_index=True)
    return stacked[np.sort(first)]


#: The fields of an interface beyond the plant and the maps: the env's period, limits and
#: declared behaviour (the certificate compared as an object: an env hands out one).
_FIELDS = ("dt", "u_max", "limits", "reset_state_key", "starts_at_rest", "certificate")


def interface_difference(a: Any, b: Any) -> str | None:
    """The first field in which two interfaces differ, or None when they are the same.

    :param a: one :class:`shields.interface.ControlInterface`.
    :param b: the other.
    """
    if not a.plant.same_polytope(b.plant):
        return "plant"
    for name in ("action_map", "output_map", *_FIELDS):
        x, y = getattr(a, name), getattr(b, name)
        same = (x is None) == (y is None) and (
            x is None or (np.array_equal(x, y) if name == "limits" else x == y)
        )
        if not same:
            return name
    return None
