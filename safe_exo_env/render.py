"""``rgb_array`` frames of ``SafeExo-v0`` drawn with plain numpy (no pygame, no display).

Left to right: the exoskeleton's actuator housing and link, pressing (through the cuff, drawn
as a spring) on the human limb, whose surface is pushed in by the displacement ``y/kh``; on the
right, a bar of the contact force against its limits ``±y_max`` with the reference as a tick,
and a small bar of the actuator force against ``±ū``.
"""

from __future__ import annotations

import itertools

import numpy as np

from safe_exo_env.config import ExoConfig

HEIGHT, WIDTH = 300, 480
_BG = (255, 255, 255)
_EXO = (90, 100, 115)
_LIMB = (232, 190, 160)
_BONE = (205, 160, 130)
_SPRING = (40, 40, 40)
_OK = (60, 170, 90)
_BAD = (210, 50, 50)
_REF = (40, 90, 220)
_LIMIT = (200, 0, 0)
_GRID = (225, 225, 225)


def _rect(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, color: tuple) -> None:
    """Fill the axis-aligned box ``[x0, x1] x [y0, y1]`` (pixels, clipped to the image)."""
    h, w = img.shape[:2]
    xa, xb = sorted((round(x0), round(x1)))
    ya, yb = sorted((round(y0), round(y1)))
    img[max(ya, 0) : min(yb + 1, h), max(xa, 0) : min(xb + 1, w)] = color


def _polyline(img: np.ndarray, pts: np.ndarray, color: tuple, width: int = 2) -> None:
    """A polyline through ``pts (n, 2)`` (x, y in pixels), sampled densely."""
    for (xa, ya), (xb, yb) in itertools.pairwise(pts):
        n = int(max(abs(xb - xa), abs(yb - ya))) + 2
        xs = np.linspace(xa, xb, n).round().astype(int)
        ys = np.linspace(ya, yb, n).round().astype(int)
        for d in range(-(width // 2), width - width // 2):
            ok = (ys + d >= 0) & (ys + d < img.shape[0]) & (xs >= 0) & (xs < img.shape[1])
            img[ys[ok] + d, xs[ok]] = color


def render_frame(y: float, ref: float, u: float, kh: float, cfg: ExoConfig) -> np.ndarray:
    """One ``(HEIGHT, WIDTH, 3)`` uint8 frame.

    :param y: contact force.
    :param ref: reference force.
    :param u: actuator force.
    :param kh: true stiffness (only sets the drawn limb compression ``y/kh``).
    :param cfg: env parameters (limits).
    """
    img = np.empty((HEIGHT, WIDTH, 3), dtype=np.uint8)
    img[:] = _BG
    mid = HEIGHT // 2
    # Displacement of the limb surface: 60 px per unit force at the softest admissible limb.
    push = float(np.clip(y / kh * 60.0 * cfg.kh_range[0], -70.0, 70.0))
    surface = 250.0 + push  # a positive force pushes the exo into the limb
    # Human limb (right of the cuff) with its bone, and the exo (left).
    _rect(img, surface, mid - 70, 360, mid + 70, _LIMB)
    _rect(img, 325, mid - 12, 355, mid + 12, _BONE)
    _rect(img, 20, mid - 45, 70, mid + 45, _EXO)
    cuff = surface - 40.0
    _rect(img, 70, mid - 10, cuff, mid + 10, _EXO)
    _rect(img, cuff, mid - 35, cuff + 8, mid + 35, _EXO)
    # The cuff-limb contact as a spring whose compression follows the force.
    xs = np.linspace(cuff + 8, surface, 9)
    ys = mid + np.array([0, 12, -12, 12, -12, 12, -12, 12, 0])
    _polyline(img, np.stack([xs, ys], axis=1), _SPRING)
    # Contact-force bar against its limits; the scale shows up to 1.5 y_max.
    bx, half = 390, 120.0
    scale = half / (1.5 * cfg.y_max)
    _rect(img, bx - 18, mid - half, bx + 18, mid + half, _GRID)
    color = _OK if abs(y) <= cfg.y_max else _BAD
    yc = float(np.clip(y, -1.5 * cfg.y_max, 1.5 * cfg.y_max))
    _rect(img, bx - 14, mid, bx + 14, mid - yc * scale, color)
    for lim in (cfg.y_max, -cfg.y_max):
        _rect(img, bx - 22, mid - lim * scale - 1, bx + 22, mid - lim * scale + 1, _LIMIT)
    r = mid - float(np.clip(ref, -1.5 * cfg.y_max, 1.5 * cfg.y_max)) * scale
    _rect(img, bx - 26, r - 2, bx + 26, r + 2, _REF)
    # Actuator-force bar (|u| <= ū by construction).
    ax = 450
    _rect(img, ax - 8, mid - half, ax + 8, mid + half, _GRID)
    _rect(img, ax - 6, mid, ax + 6, mid - u / cfg.u_max * half, _EXO)
    return img
