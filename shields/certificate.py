"""A safety certificate: the ellipsoids of (33), the estimator of (34), and what they certify.

A :class:`Certificate` is produced by :func:`shields.synthesize` and consumed by the estimator
and the shield. It carries its own plant polytope and spec, so it can be re-verified anywhere:
:meth:`Certificate.check` re-evaluates every LMI of (30)-(34) with eigenvalues, and
:meth:`Certificate.load` always does so before handing a file's contents back.

File format (JSON, ``schema = "safe-exo/certificate"``, ``schema_version = 1``): the keys of
:meth:`Certificate.to_dict`, floats written with full precision so a save/load round trip is
exact.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shields.errors import (
    CertificateError,
    CertificateFileError,
    CertificateMismatchError,
    PlantSpecError,
)
from shields.fileio import read_json, write_json
from shields.lmi import decay_lmi, max_eig, spec_norm
from shields.plant import SafetySpec, UncertainPlant, canonical_form

SCHEMA = "safe-exo/certificate"
SCHEMA_VERSION = 1
#: Default relative tolerance of the LMI checks: an LMI ``M ⪯ 0`` passes when
#: ``λ_max(M) <= tol * scale(M)``, ``scale`` being the spectral norms of its terms. Interior-point
#: solutions sit on the boundary of their LMIs to about 1e-9 relative.
CHECK_TOL = 1e-7
#: Largest condition number accepted for a ``Q_j`` (its inverse defines the norm (15)).
MAX_CONDITION = 1e12

_KEYS = ("plant", "spec", "k", "alpha0", "alpha", "a_hat", "A0", "Q", "rho", "directions", "u_max")


@dataclass(frozen=True, eq=False)
class Certificate:
    """Ellipsoids ``Q_j`` (33), estimator ``A0`` with rate ``α`` (34), and their context.

    :param Q: the shape matrices ``Q_j`` of the ellipsoids ``{x : xᵀ Q_j⁻¹ x <= 1}`` (15).
    :param rho: ``ρ_j = x_jᵀ Q_j⁻¹ x_j``, the optimal values of (33).
    :param a_hat: estimator characteristic polynomial ``s^n + â1 s^{n-1} + ... + ân`` (34).
    :param A0: its observable canonical matrix, ``canonical_form(a_hat, ·)[0]``.
    :param alpha: decay rate of the estimator error in the composite norm (23), (34).
    :param alpha0: decay rate certified for the backup loop ``u = k y`` (33).
    :param k: backup gain.
    :param u_max: input bound ``ū`` the backup respects on ``Ω_c`` (31).
    :param spec: state constraints (28) and input bound (29).
    :param plant: the plant polytope the LMIs were solved for.
    :param directions: the ``x_j`` of (32), shape ``(len(Q), n)``.
    """

    Q: list[np.ndarray]
    rho: list[float]
    a_hat: np.ndarray
    A0: np.ndarray
    alpha: float
    alpha0: float
    k: float
    u_max: float
    spec: SafetySpec
    plant: UncertainPlant
    directions: np.ndarray
    _composite: Any = field(init=False, default=None, repr=False)
    _memo: dict[Hashable, float] = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        n = self.plant.order
        if self.spec.F.shape[1] != n:
            raise CertificateError(
                f"spec.F has {self.spec.F.shape[1]} columns but the plant has order {n}"
            )
        Qs = [np.array(Qj, dtype=float) for Qj in self.Q]
        if not Qs:
            raise CertificateError("Q must hold at least one matrix, got []")
        for j, Qj in enumerate(Qs):
            if Qj.shape != (n, n) or not np.all(np.isfinite(Qj)):
                raise CertificateError(
                    f"Q[{j}] must be a finite {n}x{n} matrix (plant order {n}), got shape "
                    f"{Qj.shape}"
                )
            asym = float(np.abs(Qj - Qj.T).max())
            if asym > 1e-9 * max(float(np.abs(Qj).max()), 1e-300):
                raise CertificateError(f"Q[{j}] is not symmetric (max |Q - Qᵀ| = {asym:.3g})")
            Qj[...] = (Qj + Qj.T) / 2.0
            eig = np.linalg.eigvalsh(Qj)
            if eig[0] <= 0.0 or eig[-1] > MAX_CONDITION * eig[0]:
                raise CertificateError(
                    f"Q[{j}] must be positive definite (condition <= {MAX_CONDITION:.0e}), got "
                    f"eigenvalues {eig.tolist()}"
                )
            Qj.setflags(write=False)
        object.__setattr__(self, "Q", Qs)
        rho = [float(r) for r in np.atleast_1d(np.asarray(self.rho, dtype=float))]
        if len(rho) != len(Qs) or not all(np.isfinite(r) and r > 0.0 for r in rho):
            raise CertificateError(
                f"rho must hold {len(Qs)} finite positive values (one per Q), got {rho}"
            )
        object.__setattr__(self, "rho", rho)
        d = np.array(self.directions, dtype=float)
        if d.shape != (len(Qs), n) or not np.all(np.isfinite(d)):
            raise CertificateError(
                f"directions must have shape ({len(Qs)}, {n}) (one x_j per Q), got {d.shape}"
            )
        a_hat = np.array(self.a_hat, dtype=float)
        if a_hat.shape != (n,) or not np.all(np.isfinite(a_hat)):
            raise CertificateError(f"a_hat must hold {n} finite values, got shape {a_hat.shape}")
        A0 = np.array(self.A0, dtype=float)
        expected = canonical_form(a_hat, np.zeros(n))[0]
        if A0.shape != (n, n) or not np.allclose(A0, expected, rtol=1e-12, atol=1e-12):
            raise CertificateError(
                f"A0 must be the observable canonical form of a_hat = {a_hat.tolist()}, "
                f"got {A0.tolist()}"
            )
        for arr in (d, a_hat, A0):
            arr.setflags(write=False)
        object.__setattr__(self, "directions", d)
        object.__setattr__(self, "a_hat", a_hat)
        object.__setattr__(self, "A0", A0)
        for name, lo_ok in (("alpha", lambda v: v > 0.0), ("alpha0", lambda v: v >= 0.0)):
            v = float(getattr(self, name))
            if not np.isfinite(v) or not lo_ok(v):
                bound = "> 0" if name == "alpha" else ">= 0"
                raise CertificateError(f"{name} must be finite and {bound}, got {v!r}")
            object.__setattr__(self, name, v)
        k = float(self.k)
        if not np.isfinite(k) or k == 0.0:
            raise CertificateError(f"k must be finite and non-zero, got {self.k!r}")
        object.__setattr__(self, "k", k)
        u_max = float(self.u_max)
        if not np.isclose(u_max, self.spec.u_max, rtol=1e-12, atol=0.0):
            raise CertificateError(f"u_max = {u_max!r} differs from spec.u_max = {self.spec.u_max}")
        object.__setattr__(self, "u_max", u_max)

    # -- the norm --------------------------------------------------------------------------------
    @property
    def composite(self) -> Any:
        """The composite norm (19)-(21) of the ``Q_j``, a :class:`shields.norms.CompositeNorm`."""
        if self._composite is None:
            from shields.norms import CompositeNorm

            object.__setattr__(self, "_composite", CompositeNorm(self.Q))
        return self._composite

    def remembered(self, key: Hashable, compute: Callable[[], float]) -> float:
        """``compute()``, once per ``key`` (e.g. :mod:`shields.margin`'s SDP bounds) in a memo
        that lives and dies with this immutable certificate, and is neither saved nor compared.

        :param key: what the value depends on besides this certificate's data.
        :param compute: evaluates the value.
        """
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def norm(self, X: np.ndarray) -> np.ndarray:
        """Composite norm ``‖x‖_c`` (21) of each row of ``X``.

        :param X: states ``(..., n)``.
        """
        return self.composite(X)

    @property
    def n(self) -> int:
        """Plant order ``n``."""
        return self.plant.order

    def output_derivative_bound(self, order: int, *, radius: float = 1.0) -> float:
        """Bound on ``|y^(order)|`` (order 1 or 2) over ``x ∈ radius·Ω_c`` and ``|u| ≤ ū``.

        Inside a held step ``y' = c0 A x + c0 b u`` and ``y'' = c0 A² x + c0 A b u``; the largest
        linear functional ``v x`` over ``Ω_c`` is the support function ``max_j sqrt(v Q_j vᵀ)``.

        :param order: 1 (``ẏ``, for the backup's hold error) or 2 (``ÿ``, for the estimator's
            first-order hold).
        :param radius: the level ``r`` of ``r·Ω_c`` the state stays in.
        :raises CertificateError: if ``order`` is not 1 or 2.
        """
        if order not in (1, 2):
            raise CertificateError(f"order must be 1 or 2, got {order!r}")
        worst = 0.0
        for A, b in zip(self.plant.A, self.plant.b, strict=True):
            row = A[0] if order == 1 else (A @ A)[0]
            gain = b[0] if order == 1 else (A @ b)[0]
            worst = max(worst, radius * float(self.composite.dual(row)) + abs(gain) * self.u_max)
        return worst

    # -- verification ----------------------------------------------------------------------------
    def lmi_residuals(self) -> Iterator[tuple[str, float, float]]:
        """Every LMI of (30)-(34) as ``(label, λ_max, scale)``; it holds when ``λ_max <= 0``.

        :yield: ``(label, λ_max, scale)`` per LMI.
        """
        c0 = self.plant.c0
        out_bound = self.u_max**2 / self.k**2
        Ac = self.plant.closed_loop(self.k)
        for j, (Qj, rho, x) in enumerate(zip(self.Q, self.rho, self.directions, strict=True)):
            for i, f in enumerate(self.spec.F):
                yield f"(30) f_{i} Q_{j} f_{i}ᵀ <= 1", float(f @ Qj @ f) - 1.0, 1.0
            yield (
                f"(31) c0 Q_{j} c0ᵀ <= ū²/k² = {out_bound:.6g}",
                float(c0 @ Qj @ c0) - out_bound,
                out_bound,
            )
            block = np.block([[np.array([[rho]]), x[None, :]], [x[:, None], Qj]])
            yield (
                f"(32) [[ρ_{j}, x_{j}ᵀ], [x_{j}, Q_{j}]] ⪰ 0",
                max_eig(-block),
                max(rho, spec_norm(Qj), float(np.linalg.norm(x))),
            )
            for i, A in enumerate(Ac):
                value, scale = decay_lmi(A, Qj, self.alpha0)
                coeffs = f"a = {self.plant.a[i].tolist()}, b = {self.plant.b[i].tolist()}"
                yield (
                    f"(33) Ac_{i} Q_{j} + Q_{j} Ac_{i}ᵀ + 2 α0 Q_{j} ⪯ 0 (vertex {coeffs}, "
                    f"α0 = {self.alpha0:.6g})",
                    value,
                    scale,
                )
            value, scale = decay_lmi(self.A0, Qj, self.alpha)
            yield f"(34) A0 Q_{j} + Q_{j} A0ᵀ + 2 α Q_{j} ⪯ 0 (α = {self.alpha:.6g})", value, scale

    def check(self, tol: float = CHECK_TOL) -> None:
        """Re-verify every LMI of (30)-(34) against this certificate's own plant and spec.

        :param tol: relative tolerance: an LMI passes when ``λ_max <= tol * scale``.
        :raises CertificateError: naming the first failing LMI and its largest eigenvalue.
        """
        if not (np.isfinite(tol) and tol >= 0.0):
            raise CertificateError(f"tol must be finite and >= 0, got {tol!r}")
        for label, value, scale in self.lmi_residuals():
            if not value <= tol * scale:
                raise CertificateError(
                    f"LMI {label} fails: largest eigenvalue {value:.6g} > {tol:g} x scale "
                    f"{scale:.6g}"
                )

    # -- compatibility ---------------------------------------------------------------------------
    def _mismatch(self, plant: UncertainPlant, u_max: float | None) -> str | None:
        if plant.order != self.plant.order:
            return (
                f"the certificate is for a plant of order {self.plant.order}, the given plant "
                f"'{plant.name}' has order {plant.order}"
            )
        if not self.plant.same_polytope(plant):
            outside = [
                i
                for i in range(plant.n_vertices)
                if not self.plant.contains(plant.a[i], plant.b[i])
            ]
            if outside:
                shown = "; ".join(
                    f"a = {plant.a[i].tolist()}, b = {plant.b[i].tolist()}" for i in outside[:4]
                )
                return (
                    f"{len(outside)} vertex(es) of plant '{plant.name}' lie outside the "
                    f"certificate's polytope '{self.plant.name}' (vertices a = "
                    f"{self.plant.a.tolist()}, b = {self.plant.b.tolist()}): {shown}"
                )
        if u_max is not None and not float(u_max) >= self.u_max * (1.0 - 1e-12):
            return (
                f"the backup needs inputs up to ū = {self.u_max:g} but the actuator limit is "
                f"u_max = {u_max!r}"
            )
        return None

    def matches(self, plant: UncertainPlant, *, u_max: float | None = None) -> bool:
        """Whether this certificate covers ``plant``.

        True when ``plant``'s polytope lies inside the certificate's (every vertex in the
        certificate's convex hull, so the LMIs hold for it by convexity) and, if given, the
        actuator limit ``u_max`` admits the backup's inputs (``u_max >= ū``).

        :param plant: the plant polytope to cover.
        :param u_max: the actuator limit, if it is to be checked too.
        """
        return self._mismatch(plant, u_max) is None

    def require_matches(self, plant: UncertainPlant, u_max: float | None = None) -> None:
        """Like :meth:`matches` but raise :class:`CertificateMismatchError` saying why not.

        :param plant: the plant polytope to cover.
        :param u_max: the actuator limit, if it is to be checked too.
        :raises CertificateMismatchError: naming why the certificate does not cover the plant.
        """
        why = self._mismatch(plant, u_max)
        if why is not None:
            raise CertificateMismatchError(f"certificate does not cover this plant: {why}")

    # -- serialisation ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready contents, with ``schema`` and ``schema_version``."""
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "plant": self.plant.to_dict(),
            "spec": self.spec.to_dict(),
            "k": self.k,
            "u_max": self.u_max,
            "alpha0": self.alpha0,
            "alpha": self.alpha,
            "a_hat": self.a_hat.tolist(),
            "A0": self.A0.tolist(),
            "Q": [Qj.tolist() for Qj in self.Q],
            "rho": list(self.rho),
            "directions": self.directions.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Any) -> Certificate:
        """Inverse of :meth:`to_dict`; validates schema, keys and shapes (not the LMIs).

        :param data: the parsed JSON object.
        :raises CertificateFileError: for a malformed file (not an object, another schema or
            version, missing keys, bad contents).
        :raises CertificateError: for an invalid plant or spec.
        """
        if not isinstance(data, dict):
            raise CertificateFileError(f"expected a JSON object, got {type(data).__name__}")
        if data.get("schema") != SCHEMA:
            raise CertificateFileError(
                f"not a safe-exo certificate: schema = {data.get('schema')!r}, expected {SCHEMA!r}"
            )
        if data.get("schema_version") != SCHEMA_VERSION:
            raise CertificateFileError(
                f"unsupported schema_version {data.get('schema_version')!r}; this version of "
                f"safe-exo reads {SCHEMA_VERSION}"
            )
        missing = [key for key in _KEYS if key not in data]
        if missing:
            raise CertificateFileError(f"missing keys {missing}")
        try:
            plant = UncertainPlant.from_dict(data["plant"])
            spec = SafetySpec.from_dict(data["spec"])
            cert = cls(
                Q=[np.array(Qj, dtype=float) for Qj in data["Q"]],
                rho=data["rho"],
                a_hat=np.array(data["a_hat"], dtype=float),
                A0=np.array(data["A0"], dtype=float),
                alpha=float(data["alpha"]),
                alpha0=float(data["alpha0"]),
                k=float(data["k"]),
                u_max=float(data["u_max"]),
                spec=spec,
                plant=plant,
                directions=np.array(data["directions"], dtype=float),
            )
        except PlantSpecError as exc:
            raise CertificateError(f"invalid plant or spec: {exc}") from exc
        except (TypeError, ValueError, KeyError) as exc:
            if isinstance(exc, CertificateError):
                raise
            raise CertificateFileError(f"malformed certificate contents ({exc})") from exc
        return cert

    def save(self, path: str | Path) -> Path:
        """Write the certificate as JSON, atomically (:mod:`shields.fileio`): a crash mid-write
        leaves any previous file at ``path`` intact.

        :param path: the file to write (its folder is created if needed).
        :return: ``path``.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path, *, tol: float = CHECK_TOL) -> Certificate:
        """Read a certificate file and re-check all its LMIs against its own plant.

        :param path: the certificate file.
        :param tol: relative tolerance of the LMI checks (see :meth:`check`).
        :raises CertificateFileError: missing, unreadable, corrupt, truncated or unknown schema.
        :raises CertificateError: bad shapes, not positive definite, or an LMI fails.
        """
        path = Path(path)
        try:
            data = read_json(path)
        except FileNotFoundError as exc:
            raise CertificateFileError(f"certificate file {path} does not exist") from exc
        except (UnicodeDecodeError, OSError) as exc:  # UnicodeDecodeError is a ValueError
            raise CertificateFileError(f"cannot read certificate file {path}: {exc}") from exc
        except ValueError as exc:
            raise CertificateFileError(
                f"certificate file {path} is not valid JSON (corrupt or truncated?): {exc}"
            ) from exc
        try:
            cert = cls.from_dict(data)
            cert.check(tol)
        except CertificateError as exc:
            raise type(exc)(f"certificate file {path}: {exc}") from exc
        return cert
