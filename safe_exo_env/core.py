"""Pure-numpy core of ``SafeExo-v0``, batched over a leading env axis.

The plant is ``P(s) = kh / (me s² + be s + kh)`` in the observable canonical coordinates of
:func:`shields.plant.canonical_form` (4)-(5): ``x1 = y``, ``x2 = ẏ + (be/me) y``,
``ẋ = A(kh) x + b(kh) u`` with ``A = [[-be/me, 1], [-kh/me, 0]]``, ``b = [0, kh/me]``.
The env and the vector env are thin layers over the functions here: all matrices are built at
reset (``kh`` changes per episode) and a step is one small matrix product.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from safe_exo_env.errors import EnvConfigError, InvalidResetOptionError
from safe_exo_env.references import ReferenceGenerator, evaluate_grid, make_reference
from shields.interface import ControlInterface, LinearActionMap, ObsOutputMap
from shields.plant import canonical_form
from shields.problem import exo_plant

#: Relative resolution of the between-sample constraint check (see :func:`substeps_needed`).
CHECK_TOLERANCE = 1e-4
#: Observed ``y`` is clipped at this multiple of ``max(y_max, u_max)`` (from rest ``|y| <= ū``:
#: DC gain 1) so the observation space has finite bounds; reward, cost and info use the
#: unclipped value.
OBS_Y_FACTOR = 10.0
#: Reference-table rows built at reset at most (20 s at 50 Hz); longer episodes extend it.
TABLE_STEPS = 1000


def _positive(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise EnvConfigError(f"{name} must be a finite number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise EnvConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def derivative_bounds(
    me: float, be: float, kh_max: float, u_max: float, y_max: float, ydot_max: float
) -> tuple[float, float]:
    """Bounds on ``|ÿ|`` and ``|y⃛|`` for states in the constraint box and ``|u| <= u_max``.

    From ``me ÿ = kh (u - y) - be ẏ`` and, with ``u`` held over a step, ``me y⃛ = -kh ẏ - be ÿ``.
    """
    d2 = kh_max / me * (u_max + y_max) + be / me * ydot_max
    d3 = kh_max / me * ydot_max + be / me * d2
    return d2, d3


def substeps_needed(
    dt: float,
    me: float,
    be: float,
    kh_max: float,
    u_max: float,
    y_max: float,
    ydot_max: float,
    tol: float = CHECK_TOLERANCE,
) -> int:
    """Sub-samples per step so that a peak between sub-samples overshoots by at most ``tol``.

    Between sub-samples ``δ = dt/M`` apart, a smooth ``f`` with ``|f''| <= K`` peaks at most
    ``K δ²/8`` above its larger neighbouring sample (``f' = 0`` at the peak, which lies within
    ``δ/2`` of a sample). Applied to ``y/y_max`` (``K = d2/y_max``) and ``ẏ/ẏ_max``
    (``K = d3/ẏ_max``) with the bounds of :func:`derivative_bounds`. On the paper's plant at
    ``dt = 0.02`` this gives ``M = 10``: ≤ 8.5e-5 on ``|y|``, ≤ 9.2e-5 (relative) on ``|ẏ|``.
    """
    d2, d3 = derivative_bounds(me, be, kh_max, u_max, y_max, ydot_max)
    k = max(d2 / y_max, d3 / ydot_max)
    return max(1, math.ceil(dt * math.sqrt(k / (8.0 * tol)) - 1e-9))


@dataclass(frozen=True)
class ExoConfig:
    """Parameters of ``SafeExo-v0`` (validated; shared by the single and the vector env).

    :param me: exoskeleton mass. :param be: damping. :param kh_range: human stiffness interval.
    :param kh: fixed true stiffness (inside ``kh_range``); ``None`` draws one per episode.
    :param u_max: actuator limit ``ū``. :param y_max: contact-force limit.
    :param ydot_max: force-rate limit. :param dt: control period in seconds.
    :param substeps: sub-samples per step for the constraint check; ``None``: enough for
        :data:`CHECK_TOLERANCE` (:func:`substeps_needed`).
    :param reference: a name of :data:`~safe_exo_env.references.REFERENCES` or a generator.
    :param preview: future times (s) at which the reference is also observed.
    :param history: number of past ``y`` and ``u`` samples in the observation.
    :param action_penalty: weight ``λ`` of ``a²`` in the reward.
    :param terminate_on_violation: end the episode at the first step with ``cost > 0``.
    """

    me: float = 1.0
    be: float = 12.0
    kh_range: tuple[float, float] = (4.0, 12.0)
    kh: float | None = None
    u_max: float = 1.2
    y_max: float = 1.0
    ydot_max: float = 12.0
    dt: float = 0.02
    substeps: int | None = None
    reference: str | ReferenceGenerator = "multisine"
    preview: tuple[float, ...] = (0.2, 0.5, 1.0)
    history: int = 0
    action_penalty: float = 0.01
    terminate_on_violation: bool = False
    generator: ReferenceGenerator = field(init=False, repr=False)
    preview_steps: tuple[int, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        for name in ("me", "be", "u_max", "y_max", "ydot_max", "dt"):
            put(self, name, _positive(name, getattr(self, name)))
        try:
            lo, hi = (float(v) for v in self.kh_range)
        except (TypeError, ValueError):
            raise EnvConfigError(
                f"kh_range must be a pair (lo, hi) with 0 < lo <= hi, got {self.kh_range!r}"
            ) from None
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
            raise EnvConfigError(
                f"kh_range must be a pair (lo, hi) with 0 < lo <= hi, got {self.kh_range!r}"
            )
        put(self, "kh_range", (lo, hi))
        if self.kh is not None:
            put(self, "kh", check_kh(self.kh, self.kh_range, error=EnvConfigError, name="kh"))
        if self.substeps is None:
            m = substeps_needed(
                self.dt, self.me, self.be, hi, self.u_max, self.y_max, self.ydot_max
            )
            put(self, "substeps", m)
        elif not (isinstance(self.substeps, int | np.integer) and self.substeps >= 1):
            raise EnvConfigError(f"substeps must be an int >= 1 or None, got {self.substeps!r}")
        put(self, "substeps", int(self.substeps))
        put(self, "generator", make_reference(self.reference))
        try:
            offsets = tuple(float(d) for d in self.preview)
        except (TypeError, ValueError):
            raise EnvConfigError(
                f"preview must be a sequence of times in seconds, got {self.preview!r}"
            ) from None
        steps = []
        for d in offsets:
            s = round(d / self.dt) if math.isfinite(d) else 0
            if s < 1:
                raise EnvConfigError(
                    f"preview offsets must be finite and >= dt/2 = {self.dt / 2} s, got {d!r} "
                    f"in preview={self.preview!r}"
                )
            steps.append(s)
        put(self, "preview", offsets)
        put(self, "preview_steps", tuple(steps))
        if not (isinstance(self.history, int | np.integer) and self.history >= 0):
            raise EnvConfigError(f"history must be an int >= 0, got {self.history!r}")
        put(self, "history", int(self.history))
        lam = float(self.action_penalty)
        if not (math.isfinite(lam) and lam >= 0.0):
            raise EnvConfigError(f"action_penalty must be finite and >= 0, got {lam!r}")
        put(self, "action_penalty", lam)
        put(self, "terminate_on_violation", bool(self.terminate_on_violation))

    @property
    def is_paper_plant(self) -> bool:
        """The plant and limits of Section V, for which a certificate ships with the package."""
        return (self.me, self.be, self.kh_range, self.u_max, self.y_max, self.ydot_max) == (
            1.0,
            12.0,
            (4.0, 12.0),
            1.2,
            1.0,
            12.0,
        )

    @property
    def obs_y_bound(self) -> float:
        """Clip level of the observed ``y / y_max`` (12 with the defaults)."""
        return OBS_Y_FACTOR * max(self.y_max, self.u_max) / self.y_max

    @property
    def obs_dim(self) -> int:
        return 3 + len(self.preview_steps) + 2 * self.history

    def observation_space(self) -> spaces.Box:
        """Bounds of the layout documented in :class:`safe_exo_env.env.SafeExoEnv`."""
        p, h = len(self.preview_steps), self.history
        rb = self.generator.bound / self.y_max
        yb = self.obs_y_bound
        high = np.concatenate([[yb, 1.0], np.full(1 + p, rb), np.full(h, yb), np.ones(h)]).astype(
            np.float32
        )
        return spaces.Box(-high, high, dtype=np.float32)


def check_kh(
    value: object,
    kh_range: tuple[float, float],
    *,
    error: type[Exception] = InvalidResetOptionError,
    name: str = "options['kh']",
) -> float:
    """A true stiffness: a finite number inside the interval."""
    try:
        kh = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise error(f"{name} must be a number in kh_range {kh_range}, got {value!r}") from None
    if not (math.isfinite(kh) and kh_range[0] <= kh <= kh_range[1]):
        raise error(f"{name} must be finite and inside kh_range {kh_range}, got {value!r}")
    return kh


def check_state(value: object, name: str = "options['state']") -> np.ndarray:
    """A true initial state ``x0 = (y, ẏ + (be/me) y)``: shape (2,), finite."""
    try:
        x = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidResetOptionError(
            f"{name} must be a finite array of shape (2,), got {value!r}"
        ) from None
    if x.shape != (2,) or not np.all(np.isfinite(x)):
        raise InvalidResetOptionError(
            f"{name} must be a finite array of shape (2,) (canonical coordinates "
            f"x1 = y, x2 = ẏ + (be/me) y), got {value!r}"
        )
    return x


def continuous_matrices(kh: np.ndarray, cfg: ExoConfig) -> tuple[np.ndarray, np.ndarray]:
    """``A (N, 2, 2)`` and ``b (N, 2)`` at the true stiffnesses ``kh (N,)``, (4)-(5)."""
    kh = np.asarray(kh, dtype=float)
    a = np.stack([np.full_like(kh, cfg.be / cfg.me), kh / cfg.me], axis=-1)
    b = np.stack([np.zeros_like(kh), kh / cfg.me], axis=-1)
    A, bu, _ = canonical_form(a, b)
    return A, bu


def expm_batched(X: np.ndarray) -> np.ndarray:
    """Matrix exponential of a stack ``X (..., n, n)`` of small matrices, to double precision.

    Scaling and squaring: ``expm(X) = expm(X / 2^s)^(2^s)`` with ``θ = ‖X‖₁ / 2^s <= 1/2`` and
    the shortest Taylor polynomial whose remainder ``θ^(d+1)/(d+1)! · e^θ`` is below 1e-18
    (``d <= 16``). Plain batched numpy: ``scipy.linalg.expm`` goes through threaded OpenBLAS
    calls that take milliseconds per 3x3 matrix when other processes compete for the cores.
    """
    X = np.asarray(X, dtype=float)
    n = X.shape[-1]
    norm = np.abs(X).sum(axis=-2).max(axis=-1)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5))).astype(int)
    Xs = X / np.ldexp(1.0, s)[..., None, None]
    theta = float((norm / np.ldexp(1.0, s)).max(initial=0.0))
    degree = 1
    while degree < 16 and theta ** (degree + 1) / math.factorial(degree + 1) * 1.7 > 1e-18:
        degree += 1
    eye = np.eye(n)
    E = np.broadcast_to(eye, X.shape).copy()
    for k in range(degree, 0, -1):
        E = eye + (Xs @ E) / k
    for i in range(int(s.max(initial=0))):
        sq = s > i
        E[sq] = E[sq] @ E[sq]
    return E


def step_matrices(kh: np.ndarray, cfg: ExoConfig) -> np.ndarray:
    """Stacked sub-sample maps ``G (N, 2(M + 1) + 2, 3)`` acting on ``z = [x1, x2, u]``.

    Exact ZOH: ``[x(τ); u] = expm([[A, b], [0, 0]] τ) [x; u]`` at ``τ_m = m dt/M``, m = 0..M
    (both ends of the step, so a violation that lasts past a sample counts in both steps).
    Rows ``0:M+1`` give ``y(τ_m)/y_max``, the next ``M+1`` give ``ẏ(τ_m)/ẏ_max`` (a violation
    in the step is ``max |rows z| > 1`` over either block); the last two rows are ``x(dt)``.
    """
    A, bu = continuous_matrices(kh, cfg)
    n, m = A.shape[0], cfg.substeps
    aug = np.zeros((n, 3, 3))
    aug[:, :2, :2] = A
    aug[:, :2, 2] = bu
    # [x; u] evolves autonomously under the augmented matrix, so E(τ_m) = E(δ)^m exactly; the
    # powers cost M tiny products instead of M exponentials.
    step = expm_batched(aug * (cfg.dt / m))
    E = np.empty((n, m + 1, 3, 3))
    E[:, 0] = np.eye(3)
    for j in range(1, m + 1):
        E[:, j] = E[:, j - 1] @ step
    E = E[:, :, :2, :]  # (N, M + 1, 2, 3)
    rows_y = E[:, :, 0, :] / cfg.y_max
    rows_d = (E[:, :, 1, :] - (cfg.be / cfg.me) * E[:, :, 0, :]) / cfg.ydot_max
    return np.concatenate([rows_y, rows_d, E[:, -1]], axis=1)


def reference_rows(
    signals: Sequence[Any], cfg: ExoConfig, k0: int, k1: int, out: np.ndarray | None = None
) -> np.ndarray:
    """``rows[i, k - k0] = [ref_i(t_k), ref_i(t_k + d_1), ...] / y_max`` for ``k0 <= k < k1``.

    ``t_k = k dt``; the whole episode's table is built at reset so a step only indexes it.
    Batched over the signals (one per env), shape ``(len(signals), k1 - k0, 1 + P)``; written
    into ``out`` when given (no temporary of that size).
    """
    offs = (0, *cfg.preview_steps)
    n = k1 - k0
    r = evaluate_grid(signals, k0, n + max(offs), cfg.dt)
    r *= 1.0 / cfg.y_max
    if out is None:
        out = np.empty((len(signals), n, len(offs)))
    for j, off in enumerate(offs):
        out[:, :, j] = r[:, off : off + n]
    return out


#: The certificate synthesized for the paper's plant (shipped as package data).
CERTIFICATE_PATH = Path(__file__).resolve().parent / "data" / "exo_certificate.json"


def control_interface(cfg: ExoConfig) -> ControlInterface:
    """What a controller may assume: the stiffness *interval*, ``dt``, ``ū`` and the maps."""
    return ControlInterface(
        plant=exo_plant(cfg.kh_range, me=cfg.me, be=cfg.be),
        dt=cfg.dt,
        u_max=cfg.u_max,
        action_map=LinearActionMap(cfg.u_max),
        output_map=ObsOutputMap(index=0, scale=cfg.y_max),
        certificate_path=CERTIFICATE_PATH if cfg.is_paper_plant else None,
    )


def interpolation_residuals(G: np.ndarray, cfg: ExoConfig) -> np.ndarray:
    """Per-coordinate bounds ``R (N, 2, 3)`` for a rigorous no-violation test of one step.

    With ``g_0`` the output row at ``τ = 0`` and ``g_M`` at ``τ = dt``, each sub-sample row is
    ``g_m = (1 - s_m) g_0 + s_m g_M + r_m`` (``s_m = m/M``, m = 0..M), so for any ``z``
    ``max_m |g_m z| <= max(|g_0 z|, |g_M z|) + Σ_j R_j |z_j|`` with ``R_j = max_m |r_mj|``.
    When that bound is below 1 the full sub-sample check cannot find a violation, which lets the
    single env skip it on most steps. Index 0 is ``y/y_max``, index 1 ``ẏ/ẏ_max``.
    """
    m = cfg.substeps
    s = (np.arange(0, m + 1) / m)[None, :, None]
    out = np.empty((G.shape[0], 2, 3))
    for i, start in enumerate((0, m + 1)):
        rows = G[:, start : start + m + 1]
        r = rows - (1.0 - s) * rows[:, :1] - s * rows[:, -1:]
        out[:, i] = np.abs(r).max(axis=1)
    return out
