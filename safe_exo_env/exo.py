"""The exoskeleton of Section V: its constants, its plant, its preset synthesis problem and the
certificate that ships for it.

The plant is ``P(s) = kh / (me s² + be s + kh)`` with ``me = 1``, ``be = 12`` and the human
stiffness ``kh`` unknown in ``[4, 12]``; the constraints (28)-(29) are ``|y| <= 1``,
``|ẏ| <= 12`` and ``|u| <= 1.2``; the backup is ``u = -1.2 y`` with decay rate ``α0 = 0.5``
(33). :mod:`shields` is generic and holds none of these numbers; this module is where they live.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

from shields.certificate import Certificate
from shields.errors import PlantSpecError
from shields.plant import SafetySpec, UncertainPlant
from shields.problem import SynthesisProblem

#: Exoskeleton mass ``me`` and damping ``be`` of Section V.
PAPER_ME = 1.0
PAPER_BE = 12.0
#: The interval of the human stiffness ``kh``.
PAPER_KH_RANGE = (4.0, 12.0)
#: The true stiffness of the paper's experiments (Section V.B).
PAPER_KH = 8.0
#: Backup output feedback ``u = k y``.
PAPER_K = -1.2
#: Actuator limit ``ū`` (29).
PAPER_U_MAX = 1.2
#: Contact-force and force-rate limits (28): ``|y| <= 1``, ``|ẏ| <= 12``.
PAPER_Y_MAX = 1.0
PAPER_YDOT_MAX = 12.0
#: Decay rate each ellipsoid certifies for the backup loop (33).
PAPER_ALPHA0 = 0.5
#: What the paper reports for (34), for comparison in ``safe-exo reproduce`` and the tests.
PAPER_A_HAT = (13.60, 18.68)
PAPER_ALPHA = 0.68

#: The certificate synthesized for :func:`paper_problem` (package data).
CERTIFICATE_PATH = Path(__file__).resolve().parent / "data" / "exo_certificate.json"


@functools.cache
def shipped_certificate() -> Certificate:
    """The certificate at :data:`CERTIFICATE_PATH`, read and checked on first use, then this one
    immutable object for the process: every env of the paper's plant declares it, so the SDP
    bounds a shield memoises on it (:meth:`shields.Certificate.remembered`) serve the next. A
    corrupt file, or one failing its LMIs, is refused (:meth:`shields.Certificate.load`).
    """
    return Certificate.load(CERTIFICATE_PATH)


def exo_plant(
    kh_range: tuple[float, float] = PAPER_KH_RANGE, *, me: float = PAPER_ME, be: float = PAPER_BE
) -> UncertainPlant:
    """The human-exoskeleton plant ``kh / (me s² + be s + kh)`` over a stiffness interval.

    In the canonical coordinates (4)-(5) ``a = (be/me, kh/me)`` and ``b = (0, kh/me)``: one
    stiffness moves ``a2`` and ``b2`` together, so the polytope has two vertices (one if the
    interval is a point).

    :param kh_range: the stiffness interval ``(lo, hi)``, ``0 < lo <= hi``.
    :param me: exoskeleton mass, > 0.
    :param be: damping, > 0.
    :raises PlantSpecError: on a bad interval, mass or damping.
    """
    lo, hi = (float(v) for v in kh_range)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0.0 or lo > hi:
        raise PlantSpecError(f"kh_range must satisfy 0 < lo <= hi, got {kh_range!r}")
    if not (math.isfinite(me) and me > 0.0 and math.isfinite(be) and be > 0.0):
        raise PlantSpecError(f"me and be must be finite and > 0, got me={me!r}, be={be!r}")
    khs = (lo,) if lo == hi else (lo, hi)
    return UncertainPlant.from_vertices(
        [((be / me, kh / me), (0.0, kh / me)) for kh in khs], name="exoskeleton"
    )


def exo_spec(
    *,
    me: float = PAPER_ME,
    be: float = PAPER_BE,
    u_max: float = PAPER_U_MAX,
    ydot_max: float = PAPER_YDOT_MAX,
) -> SafetySpec:
    """The force-rate constraint (28) ``|ẏ| <= ẏ_max`` and the input bound (29).

    ``ẏ = x2 - (be/me) x1``, so the row is ``f = [-(be/me), 1] / ẏ_max`` (``[-1, 1/12]`` in
    Section V), the one state row of Section V's synthesis problem. The env checks
    ``|y| <= y_max`` as well.

    :param me: exoskeleton mass.
    :param be: damping.
    :param u_max: actuator limit ``ū``.
    :param ydot_max: force-rate limit.
    """
    return SafetySpec(F=[[-(be / me) / ydot_max, 1.0 / ydot_max]], u_max=u_max)


def paper_problem() -> SynthesisProblem:
    """The synthesis problem of Section V: plant, spec, backup gain, directions and ``α0``.

    The directions ``x_j`` of (32) are ``(1, 0)`` (``y = 1`` at ``x2 = 0``) and ``(1, be)``
    (``y = 1`` at rest, ``ẏ = 0``).
    """
    return SynthesisProblem(
        plant=exo_plant(),
        spec=exo_spec(),
        k=PAPER_K,
        directions=[[1.0, 0.0], [1.0, PAPER_BE / PAPER_ME]],
        alpha0=PAPER_ALPHA0,
    )


def is_paper_plant(
    me: float,
    be: float,
    kh_range: tuple[float, float],
    u_max: float,
    y_max: float,
    ydot_max: float,
) -> bool:
    """Whether these are the plant and limits of Section V, for which :data:`CERTIFICATE_PATH`
    holds a certificate.

    :param me: exoskeleton mass.
    :param be: damping.
    :param kh_range: stiffness interval.
    :param u_max: actuator limit.
    :param y_max: contact-force limit.
    :param ydot_max: force-rate limit.
    """
    return (me, be, tuple(kh_range), u_max, y_max, ydot_max) == (
        PAPER_ME,
        PAPER_BE,
        PAPER_KH_RANGE,
        PAPER_U_MAX,
        PAPER_Y_MAX,
        PAPER_YDOT_MAX,
    )
