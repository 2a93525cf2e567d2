"""The quadratic norm (15) and the composite quadratic norm (19)-(21), exact and fast.

``‖x‖_q = sqrt(xᵀ Q⁻¹ x)`` (15). For ``Q_1, ..., Q_N ≻ 0`` the composite norm (19)-(21) is

    ‖x‖_c² = min_{γ ∈ simplex} xᵀ Q(γ)⁻¹ x,    Q(γ) = Σ_j γ_j Q_j,

whose unit ball is the convex hull of the ellipsoids ``{x : xᵀ Q_j⁻¹ x ≤ 1}`` (Hu & Lin 2003)
and whose dual norm is the support function ``h(v) = max_j sqrt(vᵀ Q_j v)``.
``f(γ) = xᵀ Q(γ)⁻¹ x`` is convex and smooth on the closed simplex, with ``∂f/∂γ_j = -zᵀ Q_j z``
for ``z = Q(γ)⁻¹ x``. Weak duality gives, for every ``γ``, the certificate

    f(γ) / (1 + η) ≤ ‖x‖_c² ≤ f(γ),    η = max_j zᵀ Q_j z / f(γ) - 1 ≥ 0,

and ``η = 0`` exactly at the optimum (the KKT conditions). Every value returned is
``f(γ)`` at a feasible ``γ``, so even an unconverged iteration could only over-estimate the
norm (the safe side for a barrier). Evaluation uses no solver:

* one ellipsoid left: a precomputed Cholesky factor;
* two: simultaneous diagonalisation ``Q_a = L Lᵀ``, ``L⁻¹ Q_b L⁻ᵀ = V Λ Vᵀ``, ``w = Vᵀ L⁻¹ x``
  turns ``f`` into ``Σ_i w_i² / (λ_i + γ (1 - λ_i))``; for ``n = 2`` its minimiser is closed
  form, otherwise a bracketed Newton iteration on ``f'`` finds it to machine precision;
* three or more: the best point on the simplex edges (each edge solved exactly as above) and,
  when it fails the KKT test, an active-set projected Newton method over the simplex from
  there, vectorised over rows and stopped by the duality-gap certificate above.

Ellipsoids contained in another one (``Q_j ⪯ Q_k``) never change the hull; they are dropped
at construction (their weight is reported as 0). Accuracy is to a few ulps times the condition
number of the ``Q_j`` as long as ``xᵀ Q_j⁻¹ x`` is a normal float (``|x|`` roughly within
1e-150 .. 1e150 of the ellipsoids' scale); :mod:`benchmarks.bench_norms` measures speed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular

from shields.errors import CertificateError, InvalidStateError

_SYM_RTOL = 1e-9  # asymmetry tolerated (relative to the largest entry) before symmetrising
_COND_MAX = 1e12  # beyond this condition number 1e-9 accuracy cannot be promised
_GAP_TOL = 1e-13  # relative duality gap η at which the simplex search stops
_MAX_ITER = 200  # simplex active-set iterations (typically fewer than 10 are used)
_NEWTON_ITER = 80  # bracketed Newton on f'(γ); bisection alone would need about 53
_SCALAR_ROWS = 12  # below this many rows plain Python floats beat numpy's per-call overhead
_EPS = float(np.finfo(float).eps)


def _matrix(Q: ArrayLike, name: str) -> np.ndarray:
    """Validate one ellipsoid matrix and return a symmetrised float64 copy."""
    try:
        arr = np.array(Q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CertificateError(f"{name} must be a numeric (n, n) matrix, got {Q!r}") from exc
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
        raise CertificateError(f"{name} must be a square (n, n) matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CertificateError(f"{name} must be finite, got {arr.tolist()}")
    scale = float(np.max(np.abs(arr)))
    asym = float(np.max(np.abs(arr - arr.T)))
    if asym > _SYM_RTOL * scale:
        raise CertificateError(
            f"{name} must be symmetric: max |{name} - {name}ᵀ| = {asym:.3g} exceeds "
            f"{_SYM_RTOL:g} x max |{name}| = {_SYM_RTOL * scale:.3g}"
        )
    arr = 0.5 * (arr + arr.T)
    eig = np.linalg.eigvalsh(arr)
    if not eig[0] > eig[-1] / _COND_MAX:
        raise CertificateError(
            f"{name} must be positive definite (condition number below {_COND_MAX:g}); its "
            f"eigenvalues range from {eig[0]:.6g} to {eig[-1]:.6g}"
        )
    return arr


def _states(X: ArrayLike, n: int, name: str = "X") -> np.ndarray:
    """``X`` as a finite float64 array whose last axis has length ``n``."""
    try:
        arr = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidStateError(f"{name} must be numeric of shape (..., {n}), got {X!r}") from exc
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise InvalidStateError(
            f"{name} must have shape (..., {n}) to match the {n}-dimensional norm, got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidStateError(f"{name} must be finite; the norm of a NaN/inf vector is undefined")
    return arr


def quadratic_norm(X: ArrayLike, Q: ArrayLike) -> np.ndarray:
    """Quadratic norm (15), ``sqrt(xᵀ Q⁻¹ x)``, by a Cholesky solve.

    :param X: states ``(..., n)``.
    :param Q: the ellipsoid matrix ``(n, n)``, symmetric positive definite.
    :return: norms of shape ``(...)`` (a float for a single vector).
    :raises CertificateError: ``Q`` is malformed; :class:`InvalidStateError` for bad ``X``.
    """
    Qm = _matrix(Q, "Q")
    n = Qm.shape[0]
    Xa = _states(X, n)
    Y = solve_triangular(np.linalg.cholesky(Qm), Xa.reshape(-1, n).T, lower=True)
    return np.sqrt(np.einsum("im,im->m", Y, Y)).reshape(Xa.shape[:-1])[()]


def _lmax(Linv: np.ndarray, Qj: np.ndarray) -> float:
    """Largest eigenvalue of ``L⁻¹ Q_j L⁻ᵀ``: ``≤ 1`` iff ``Q_j ⪯ L Lᵀ``."""
    return float(np.linalg.eigvalsh(Linv @ Qj @ Linv.T)[-1])


class PairForm(NamedTuple):
    """The two-ellipsoid closed form in the plane, rescaled so that it costs a few products.

    With ``w = T x`` (:meth:`CompositeNorm.diagonal_form`), ``λ_1 < 1 < λ_2``,
    ``e_1 = 1 − λ_1``, ``e_2 = λ_2 − 1``, ``s_i = |w_i| √e_i`` and ``κ = e_2 λ_1 + e_1 λ_2``, the
    minimiser of ``Σ w_i² / d_i(γ)`` is ``γ = 0`` when ``s_1 λ_2 ≤ s_2 λ_1``, ``γ = 1`` when
    ``s_1 ≥ s_2``, and otherwise satisfies ``d_i ∝ s_i``, where
    ``‖x‖_c² = (e_2 s_1 + e_1 s_2)² / (e_1 e_2 κ)``. In the coordinates ``p = D w`` with
    ``D = diag(e_2 √e_1, e_1 √e_2) / √(e_1 e_2 κ)`` and ``A = |p_1|``, ``B = |p_2|``:

    * ``A·r0 ≤ B`` (``γ = 0``): ``‖x‖_c² = g0 · (A², B²)``;
    * else ``A·r1 ≥ B`` (``γ = 1``): ``‖x‖_c² = g1 · (A², B²)``;
    * else: ``‖x‖_c² = (A + B)²``.
    """

    D: np.ndarray
    r0: float
    r1: float
    g0: tuple[float, float]
    g1: tuple[float, float]

    @classmethod
    def of(cls, lam: Sequence[float]) -> PairForm:
        l1, l2 = float(lam[0]), float(lam[1])
        e1, e2 = 1.0 - l1, l2 - 1.0
        c = e1 * e2 * (e2 * l1 + e1 * l2)
        a1, a2 = c / (e2 * e2 * e1), c / (e1 * e1 * e2)  # w_1² = a1 p_1², w_2² = a2 p_2²
        D = np.diag([e2 * math.sqrt(e1), e1 * math.sqrt(e2)]) / math.sqrt(c)
        return cls(D, l2 * e1 / (l1 * e2), e1 / e2, (a1 / l1, a2 / l2), (a1, a2))

    def scalar(self, p1: float, p2: float) -> float:
        """``‖x‖_c²`` for one ``p = D T x``, in plain floats (for few rows, where numpy's
        per-call overhead would dominate)."""
        _, r0, r1, (a0, b0), (a1, b1) = self
        A = p1 if p1 >= 0.0 else -p1
        B = p2 if p2 >= 0.0 else -p2
        if A * r0 <= B:
            return A * A * a0 + B * B * b0
        if A * r1 >= B:
            return A * A * a1 + B * B * b1
        return (A + B) * (A + B)

    def squared(self, P: np.ndarray) -> np.ndarray:
        """``‖x‖_c²`` for rows ``P = (D T X)ᵀ`` of shape ``(m, 2)``."""
        AB = np.abs(P)
        A, B = AB[:, 0], AB[:, 1]
        S = AB * AB
        s = A + B
        return np.where(
            A * self.r0 <= B,
            S @ np.array(self.g0),
            np.where(A * self.r1 >= B, S @ np.array(self.g1), s * s),
        )


class CompositeNorm:
    """Composite quadratic norm (19)-(21) of the ellipsoids ``Q_1, ..., Q_N``.

    :param Q: the matrices ``Q_j``, each ``(n, n)``, symmetric (to 1e-9 relative, then
        symmetrised) and positive definite.
    :param method: ``"auto"`` uses the fast paths described in the module docstring;
        ``"general"`` forces the active-set simplex method on all ``N`` ellipsoids (a
        cross-check and a benchmark baseline).
    :raises CertificateError: naming the offending ``Q[j]`` and why.
    """

    Q: tuple[np.ndarray, ...]
    n: int
    n_ellipsoids: int

    def __init__(self, Q: Sequence[ArrayLike], method: Literal["auto", "general"] = "auto") -> None:
        if isinstance(Q, np.ndarray) and Q.ndim == 2:
            raise CertificateError(
                f"Q must be a sequence of (n, n) matrices; got one 2-D array of shape {Q.shape} "
                "(wrap a single matrix in a list)"
            )
        if method not in ("auto", "general"):
            raise CertificateError(f"method must be 'auto' or 'general', got {method!r}")
        try:
            mats = [_matrix(Qj, f"Q[{j}]") for j, Qj in enumerate(Q)]
        except TypeError as exc:
            raise CertificateError(f"Q must be a sequence of (n, n) matrices, got {Q!r}") from exc
        if not mats:
            raise CertificateError("Q must hold at least one (n, n) matrix, got none")
        n = mats[0].shape[0]
        for j, Qj in enumerate(mats):
            if Qj.shape != (n, n):
                raise CertificateError(
                    f"Q[{j}] has shape {Qj.shape} but Q[0] has shape {(n, n)}; all must match"
                )
            Qj.setflags(write=False)
        self.Q = tuple(mats)
        self.n = n
        self.n_ellipsoids = len(mats)
        Linv = [solve_triangular(np.linalg.cholesky(Qj), np.eye(n), lower=True) for Qj in mats]
        self._keep = self._undominated(mats, Linv) if method == "auto" else list(range(len(mats)))
        keep = self._keep
        self._Lt = np.stack([np.linalg.cholesky(mats[j]).T for j in keep])  # h(v)² = |Lᵀv|²
        self._scalar: tuple[float, ...] | None = None
        if len(keep) == 1 and method == "auto":
            self._mode = "single"
            self._T = Linv[keep[0]]
        elif len(keep) == 2 and method == "auto":
            self._setup_pair(mats, Linv)
        else:
            self._mode = "general"
            self._Qs = np.stack([mats[j] for j in keep])
            self._Linv = np.stack([Linv[j] for j in keep])
            self._pairs = None
            if method == "auto":  # every edge of the simplex, diagonalised for the warm start
                pairs = [(a, b) for a in range(len(keep)) for b in range(a + 1, len(keep))]
                eig = [
                    np.linalg.eigh(self._Linv[a] @ self._Qs[b] @ self._Linv[a].T) for a, b in pairs
                ]
                self._pairs = (
                    np.array(pairs),
                    np.stack(
                        [V.T @ self._Linv[a] for (a, _), (_, V) in zip(pairs, eig, strict=True)]
                    ),
                    np.stack([lam for lam, _ in eig]),
                )

    @staticmethod
    def _undominated(mats: list[np.ndarray], Linv: list[np.ndarray]) -> list[int]:
        """Indices of the ellipsoids not inside another one (ties keep the lowest index)."""
        N = len(mats)
        inside = [[j != k and _lmax(Linv[k], mats[j]) <= 1.0 for k in range(N)] for j in range(N)]
        return [
            j
            for j in range(N)
            if not any(inside[j][k] and (not inside[k][j] or k < j) for k in range(N))
        ]

    def _setup_pair(self, mats: list[np.ndarray], Linv: list[np.ndarray]) -> None:
        a, b = self._keep
        lam, V = np.linalg.eigh(Linv[a] @ mats[b] @ Linv[a].T)
        if lam[-1] <= 1.0 or lam[0] >= 1.0:  # containment hidden by round-off in _undominated
            self._keep = [a] if lam[-1] <= 1.0 else [b]
            self._mode = "single"
            self._T = Linv[self._keep[0]]
            self._Lt = self._Lt[[0] if lam[-1] <= 1.0 else [1]]
            return
        self._mode = "pair"
        self._T = V.T @ Linv[a]  # w = T x diagonalises both: Q(γ)⁻¹ = Tᵀ diag(1/d(γ)) T
        self._lam = lam
        self._c = 1.0 - lam  # d_i(γ) = λ_i + γ c_i, γ the weight of Q_a
        if self.n == 2:
            self._plane = PairForm.of(lam)
            self._plane_map = np.ascontiguousarray((self._plane.D @ self._T).T)
            (t00, t10), (t01, t11) = self._plane_map.tolist()
            self._scalar = (t00, t01, t10, t11)

    # ----------------------------------------------------------------------------- core
    def _solve(
        self, X: np.ndarray, full: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """``(‖x‖_c², γ* over the kept ellipsoids, z = Q(γ*)⁻¹ x)`` for rows ``X (m, n)``.

        With ``full=False`` only the first item is computed (the others are ``None``) unless
        the method yields them anyway.
        """
        if self._mode == "single":
            W = X @ self._T.T
            f = np.einsum("mi,mi->m", W, W)
            return (f, np.ones((X.shape[0], 1)), W @ self._T) if full else (f, None, None)
        if self._mode == "pair" and self.n == 2 and not full:
            return self._plane.squared(X @ self._plane_map), None, None
        if self._mode == "pair":
            W = X @ self._T.T
            gam = _edge_gamma(W, self._lam)
            Wd = W / (self._lam + gam[:, None] * self._c)
            f = np.einsum("mi,mi->m", W, Wd)
            if not full:
                return f, None, None
            return f, np.stack([gam, 1.0 - gam], axis=1), Wd @ self._T
        scale = np.max(np.abs(X), axis=1, keepdims=True)
        scale[scale == 0.0] = 1.0
        Xs = X / scale
        f, gam, z = _simplex_min(Xs, self._Qs, self._Linv, self._edge_start(Xs))
        return f * scale[:, 0] ** 2, gam, z * scale

    def _edge_start(self, X: np.ndarray) -> np.ndarray | None:
        """The best point on the simplex edges (vertices included), exact per edge.

        Most optima have at most two active ellipsoids (generically at most ``n``), so this
        often already passes the KKT test and the simplex search stops at once.
        """
        if self._pairs is None:
            return None
        idx, T, lam = self._pairs
        m, P = X.shape[0], len(idx)
        W = np.einsum("pab,mb->mpa", T, X).reshape(m * P, self.n)
        lam_rows = np.broadcast_to(lam, (m, P, self.n)).reshape(m * P, self.n)
        g = _edge_gamma(W, lam_rows)
        f = np.einsum("ki,ki->k", W, W / (lam_rows + g[:, None] * (1.0 - lam_rows)))
        best = f.reshape(m, P).argmin(axis=1)
        g = g.reshape(m, P)[np.arange(m), best]
        start = np.zeros((m, self._Qs.shape[0]))
        start[np.arange(m), idx[best, 0]] = g
        start[np.arange(m), idx[best, 1]] += 1.0 - g
        return start

    def _full_weights(self, gam: np.ndarray) -> np.ndarray:
        out = np.zeros((gam.shape[0], self.n_ellipsoids))
        out[:, self._keep] = gam
        return out

    # ----------------------------------------------------------------------------- API
    def _rows(self, X: ArrayLike, name: str = "X") -> tuple[np.ndarray, tuple[int, ...]]:
        arr = _states(X, self.n, name)
        return np.ascontiguousarray(arr.reshape(-1, self.n)), arr.shape[:-1]

    def __call__(self, X: ArrayLike) -> np.ndarray:
        """Composite norm (21) of each row: ``(..., n) -> (...)`` (a float for one vector)."""
        Xm, batch = self._rows(X)
        out = np.empty(Xm.shape[0])
        if self._scalar is not None and Xm.shape[0] < _SCALAR_ROWS:
            self.into(Xm, out)
        else:
            np.sqrt(self._solve(Xm, full=False)[0], out=out)
        return out.reshape(batch)[()]

    def squared(self, X: ArrayLike) -> np.ndarray:
        """``‖x‖_c²``, the composite Lyapunov function ``V_c`` (19): ``(..., n) -> (...)``."""
        Xm, batch = self._rows(X)
        return self._solve(Xm, full=False)[0].reshape(batch)[()]

    def weights(self, X: ArrayLike) -> np.ndarray:
        """An optimal ``γ*`` of (19) for each row, ``(..., N)`` (any vertex is optimal at x = 0)."""
        Xm, batch = self._rows(X)
        return self._full_weights(self._solve(Xm)[1]).reshape(*batch, self.n_ellipsoids)

    def gradient(self, X: ArrayLike) -> np.ndarray:
        """``∇‖x‖_c = Q(γ*)⁻¹ x / ‖x‖_c``, ``(..., n)``; at ``x = 0`` it returns the
        subgradient 0."""
        Xm, batch = self._rows(X)
        f, _, z = self._solve(Xm)
        r = np.sqrt(f)
        return (z / np.where(r > 0.0, r, 1.0)[:, None]).reshape(*batch, self.n)

    def diagonal_form(self) -> tuple[np.ndarray, np.ndarray | None] | None:
        """``(T, λ)`` such that, with ``w = T x``, ``‖x‖_c² = min_γ Σ w_i² / (λ_i + γ(1 − λ_i))``.

        ``λ`` is None when one ellipsoid is left (then ``‖x‖_c² = |w|²``); the whole result is
        None for three or more ellipsoids, which have no such form. Lets a caller fold ``T``
        into its own linear maps (see :mod:`shields.fastpath`). For two ellipsoids ``λ`` is
        ascending with ``λ_1 < 1 < λ_n`` (neither ellipsoid contains the other) and ``γ`` is the
        weight of the first kept ellipsoid.
        """
        if self._mode == "single":
            return self._T.copy(), None
        if self._mode == "pair":
            return self._T.copy(), self._lam.copy()
        return None

    def dual(self, V: ArrayLike) -> np.ndarray:
        """Dual norm, the support function of the unit ball: ``max_j sqrt(vᵀ Q_j v)``."""
        Vm, batch = self._rows(V, "V")
        U = np.einsum("jab,mb->mja", self._Lt, Vm)
        return np.sqrt(np.einsum("mja,mja->mj", U, U).max(axis=1)).reshape(batch)[()]

    def into(self, X: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Hot path: norms of the rows of ``X (m, n)`` (float64) written into ``out (m,)``.

        Only shapes are checked up front; a non-finite result (from a non-finite ``X``) raises
        :class:`InvalidStateError` after the fact.
        """
        m = X.shape[0]
        if X.shape != (m, self.n) or out.shape != (m,):
            raise InvalidStateError(
                f"into needs X of shape (m, {self.n}) and out of shape (m,), got X {X.shape} "
                f"and out {out.shape}"
            )
        sc = self._scalar
        if sc is not None and m < _SCALAR_ROWS:
            t00, t01, t10, t11 = sc
            plane = self._plane.scalar
            for i, (x0, x1) in enumerate(X.tolist()):
                f = plane(t00 * x0 + t01 * x1, t10 * x0 + t11 * x1)
                if not f < math.inf:  # also catches NaN
                    raise InvalidStateError(f"X must be finite, got row {i}: {[x0, x1]}")
                out[i] = math.sqrt(f)
            return out
        np.sqrt(self._solve(X, full=False)[0], out=out)
        if not np.all(np.isfinite(out)):
            raise InvalidStateError("X must be finite; into got a NaN/inf row")
        return out

    def __repr__(self) -> str:
        return f"CompositeNorm(n={self.n}, n_ellipsoids={self.n_ellipsoids}, mode={self._mode!r})"


def _edge_gamma(W: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Minimiser on [0, 1] of the convex ``f(γ) = Σ_i w_i² / d_i(γ)``, ``d_i = λ_i + γ(1 - λ_i)``.

    :param W: the diagonalised states ``(m, n)``.
    :param lam: the generalised eigenvalues, ``(n,)`` or one row per state ``(m, n)``.
    """
    if W.shape[1] == 2 and np.all((lam[..., 0] < 1.0) & (lam[..., 1] > 1.0)):
        return _edge_gamma_2(W, lam)
    return _edge_gamma_newton(W, np.broadcast_to(lam, W.shape))


def _edge_gamma_2(W: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Closed form for n = 2 with ``λ_1 < 1 < λ_2``.

    ``f'(γ) = 0`` reads ``s_1 / d_1 = s_2 / d_2`` with ``s_i = |w_i| sqrt|1 - λ_i|``, a linear
    equation ``s_1 d_2(γ) - s_2 d_1(γ) = 0`` whose left side falls with γ, so clipping its
    root to ``[0, 1]`` picks the optimal endpoint when the root lies outside.
    """
    l1, l2 = lam[..., 0], lam[..., 1]
    s1 = np.abs(W[:, 0]) * np.sqrt(1.0 - l1)
    s2 = np.abs(W[:, 1]) * np.sqrt(l2 - 1.0)
    num = s1 * l2 - s2 * l1
    den = s1 * (l2 - 1.0) + s2 * (1.0 - l1)
    # den = 0 only at x = 0, where num = 0 too and any γ is optimal
    return np.clip(num / np.maximum(den, np.finfo(float).tiny), 0.0, 1.0)


def _edge_gamma_newton(W: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Any n: bracketed Newton on the increasing ``f'``, bisecting when a step leaves [lo, hi]."""
    c = 1.0 - lam
    W2 = W * W
    fp0 = -np.einsum("mi,mi->m", W2, c / lam**2)
    fp1 = -np.einsum("mi,mi->m", W2, c)
    gam = np.where(fp0 >= 0.0, 0.0, 1.0)  # f' rises; f'(0) ≥ 0 -> 0, f'(1) ≤ 0 -> 1
    idx = np.flatnonzero((fp0 < 0.0) & (fp1 > 0.0))
    W2, lam, c = W2[idx], lam[idx], c[idx]
    lo, hi = np.zeros(idx.size), np.ones(idx.size)
    g = fp0[idx] / (fp0[idx] - fp1[idx])
    for _ in range(_NEWTON_ITER):
        if idx.size == 0:
            break
        D = lam + g[:, None] * c
        A = W2 * c / (D * D)
        fp = -A.sum(axis=1)
        fpp = 2.0 * np.einsum("mi,mi->m", A, c / D)
        lo = np.where(fp < 0.0, g, lo)
        hi = np.where(fp > 0.0, g, hi)
        gn = g - fp / fpp
        out = ~((gn >= lo) & (gn <= hi))
        gn[out] = 0.5 * (lo[out] + hi[out])
        done = (np.abs(gn - g) <= 4.0 * _EPS) | (hi - lo <= 4.0 * _EPS)
        gam[idx[done]] = gn[done]
        keep = ~done
        idx, W2, lam, c, g, lo, hi = (v[keep] for v in (idx, W2, lam, c, gn, lo, hi))
    gam[idx] = g
    return gam


def _simplex_min(
    X: np.ndarray, Qs: np.ndarray, Linv: np.ndarray, start: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimise ``f(γ) = xᵀ Q(γ)⁻¹ x`` over the simplex for each row of ``X`` (19)-(20).

    Active-set projected Newton: start at ``start`` (default: the best vertex), whose support
    is the first active set; on the current face take the Newton
    step (pseudo-inverse of the projected Hessian ``H = 2 Wᵀ Q(γ)⁻¹ W``, ``W = [Q_j z]``, whose
    null directions leave ``f`` unchanged), with a ratio test that drops a weight hitting 0 and
    Armijo backtracking; free a vertex ``j`` once its violation ``zᵀ Q_j z - f`` exceeds the
    spread of ``zᵀ Q_k z`` over the face. Stop when the duality gap ``η ≤ _GAP_TOL``.

    :return: ``(f*, γ* (m, N), z* (m, n))``.
    """
    m, n = X.shape
    N = Qs.shape[0]
    if start is None:
        Y = np.einsum("jab,mb->mja", Linv, X)
        start = np.zeros((m, N))
        start[np.arange(m), np.einsum("mja,mja->mj", Y, Y).argmin(axis=1)] = 1.0
    gamma = start
    active = gamma > 0.0
    f_out, z_out = np.empty(m), np.empty((m, n))
    todo = np.arange(m)
    eye = np.eye(N)
    for _ in range(_MAX_ITER):
        g, a, x = gamma[todo], active[todo], X[todo]
        Qg = np.einsum("kj,jab->kab", g, Qs)
        z = np.linalg.solve(Qg, x[:, :, None])[:, :, 0]
        f = np.einsum("ka,ka->k", x, z)
        Qz = np.einsum("jab,kb->kja", Qs, z)
        q = np.einsum("kja,ka->kj", Qz, z)  # zᵀ Q_j z = -∂f/∂γ_j
        f_out[todo], z_out[todo] = f, z
        left = q.max(axis=1) > f * (1.0 + _GAP_TOL)
        if not left.any():
            break
        if not left.all():
            todo, g, a, x, f, Qg, Qz, q = (v[left] for v in (todo, g, a, x, f, Qg, Qz, q))
        k = np.arange(todo.size)
        spread = np.where(a, q, -np.inf).max(axis=1) - np.where(a, q, np.inf).min(axis=1)
        q_out = np.where(a, -np.inf, q)
        j_in = q_out.argmax(axis=1)
        add = q_out[k, j_in] - f > spread
        a[k[add], j_in[add]] = True

        af = a.astype(float)
        P = af[:, :, None] * eye - af[:, :, None] * af[:, None, :] / af.sum(axis=1)[:, None, None]
        PW = P @ Qz
        w, U = np.linalg.eigh(2.0 * PW @ np.linalg.solve(Qg, PW.transpose(0, 2, 1)))
        w_inv = np.where(w > 1e-13 * w[:, -1:], 1.0 / np.where(w > 0.0, w, 1.0), 0.0)
        d = np.einsum("kjl,kl,kil,ki->kj", U, w_inv, U, np.einsum("kjl,kl->kj", P, q))
        d = np.einsum("kjl,kl->kj", P, d)  # keep it on the face despite eigenvector round-off
        ratio = np.where(d < 0.0, g / np.where(d < 0.0, -d, 1.0), np.inf)
        j_blk = ratio.argmin(axis=1)
        t_max = ratio[k, j_blk]
        # A zero weight that the Newton step would push negative: if it was just freed, step
        # towards its vertex instead (a descent direction, as its violation is positive);
        # otherwise bind it again and retry next iteration.
        stuck = t_max <= 0.0
        fw = stuck & add & (j_blk == j_in)
        rebind = stuck & ~fw
        a[k[rebind], j_blk[rebind]] = False
        d[fw] = eye[j_in[fw]] - g[fw]
        d[rebind] = 0.0
        t_max[fw] = 1.0
        t = np.minimum(1.0, t_max)
        t[rebind] = 0.0
        slope = -np.einsum("kj,kj->k", q, d)
        # Inside Newton's quadratic region the full step is taken: there the predicted decrease
        # is below the round-off of f and a value test would reject good steps.
        ok = (-slope <= 1e-8 * f) & ~fw
        for _ in range(60):
            if ok.all():
                break
            Qt = np.einsum("kj,jab->kab", g + t[:, None] * d, Qs)
            ft = np.einsum("ka,ka->k", x, np.linalg.solve(Qt, x[:, :, None])[:, :, 0])
            ok |= ft <= f + 1e-4 * t * slope + 8.0 * _EPS * f
            t = np.where(ok, t, 0.5 * t)
        t[~ok] = 0.0
        hit = (t == t_max) & (t > 0.0) & ~fw
        g = np.maximum(g + t[:, None] * d, 0.0)
        g[k[hit], j_blk[hit]] = 0.0
        a[k[hit], j_blk[hit]] = False
        gamma[todo] = g / g.sum(axis=1, keepdims=True)
        active[todo] = a
    return f_out, gamma, z_out
