"""The single-env kernel of :class:`shields.core.ShieldCore`, compiled to straight-line floats.

A Gymnasium step of ``SafeExo-v0`` costs about three microseconds, and numpy spends about one
per call on tiny arrays, so a batch-of-one pass through the numpy core would cost several env
steps. This kernel does the core's per-sample arithmetic in Python floats:

* the filter update ``θ' = Φ θ + G [y_k; y_{k+1}; u_k]`` (first-order hold on ``y``, see
  :mod:`shields.estimator`), in the modal coordinates of ``Φ`` when it has real eigenvalues;
* the vertex estimates (13) straight in coordinates that diagonalise the composite norm,
  ``p = D T M_i θ'`` (``T`` from :meth:`shields.norms.CompositeNorm.diagonal_form`, ``D``
  a diagonal scaling that simplifies the closed form below);
* the composite norm of each estimate (in closed form for one ellipsoid, or two in the
  plane; for two in higher dimension by a bracketed Newton iteration, see
  :func:`newton_source`), the largest over the vertices, ``B̂`` (35), and the hysteresis switch
  of Fig. 3.

The closed form for two ellipsoids in the plane is :class:`shields.norms.PairForm`: in its
rescaled coordinates ``p`` it costs two absolute values, two comparisons and a few products.

At construction the matrices are written out as one Python function with their entries as
literals (``repr`` round-trips floats exactly) and zero entries dropped, then compiled once, as
``sympy.lambdify`` does; :attr:`ScalarShield.source` keeps the text. The kernel exists for one
or two ellipsoids; with three or more the wrapper runs the numpy core through
:class:`BatchOfOne`. The tests check both against the numpy core.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from types import MethodType

import numpy as np

from shields.core import ShieldCore
from shields.errors import InvalidStateError
from shields.estimator import EstimatorModel, offset_table
from shields.norms import _EPS, _NEWTON_ITER, PairForm

_MODAL_COND = 1e6  # modal coordinates only with a well-conditioned eigenvector basis


def _linear(row: np.ndarray, names: Sequence[str]) -> str:
    terms = [f"{float(c)!r} * {v}" for c, v in zip(row, names, strict=True) if c != 0.0]
    return " + ".join(terms) if terms else "0.0"


def _modal_basis(Phi: np.ndarray) -> np.ndarray:
    """``V`` with ``V⁻¹ Φ V`` diagonal, block by block (the y- and u-filters), or the identity
    when a block has complex eigenvalues or an ill-conditioned eigenbasis (then the update
    stays in filter coordinates)."""
    n2 = Phi.shape[0]
    n = n2 // 2
    blocks = (Phi[:n, :n], Phi[n:, n:])
    if np.any(Phi[:n, n:]) or np.any(Phi[n:, :n]):
        return np.eye(n2)
    V = np.zeros((n2, n2))
    for i, block in enumerate(blocks):
        lam, vec = np.linalg.eig(block)
        if np.any(np.iscomplex(lam)) or np.linalg.cond(vec) > _MODAL_COND:
            return np.eye(n2)
        V[i * n : (i + 1) * n, i * n : (i + 1) * n] = vec.real
    return V


def _pair_lines(p1: str, p2: str, form: PairForm) -> list[str]:
    """Lines setting ``f = ‖x‖_c²`` from ``p = D w`` (see :class:`shields.norms.PairForm`)."""
    (g00, g01), (g10, g11) = form.g0, form.g1
    return [
        f"A = {p1} if {p1} >= 0.0 else -{p1}",
        f"B = {p2} if {p2} >= 0.0 else -{p2}",
        f"if A * {form.r0!r} <= B:",  # γ = 0: the first ellipsoid
        f"    f = A * A * {g00!r} + B * B * {g01!r}",
        f"elif A * {form.r1!r} >= B:",  # γ = 1: the second
        f"    f = A * A * {g10!r} + B * B * {g11!r}",
        "else:",
        "    f = (A + B) * (A + B)",
    ]


def newton_source(lam: Sequence[float], name: str = "pair_min") -> str:
    """Source of ``name(w_1, ..., w_n) -> ‖x‖_c²`` for two ellipsoids in any dimension.

    ``w = T x`` are the diagonal coordinates and ``lam`` the generalised eigenvalues. It is the
    bracketed Newton iteration on ``f'(γ)`` of :func:`shields.norms._edge_gamma_newton`,
    unrolled over the coordinates with the constants as literals; ``f`` is evaluated at the
    feasible ``γ`` found, so an unconverged iteration could only over-estimate the norm.
    """
    n = len(lam)
    lam = [float(v) for v in lam]
    c = [1.0 - v for v in lam]
    idx = range(n)

    def total(term: Callable[[int], str]) -> str:
        return " + ".join(term(i) for i in idx)

    body = [
        *(f"a{i} = w{i} * w{i}" for i in idx),
        f"fp0 = -({total(lambda i: f'a{i} * {c[i] / lam[i] ** 2!r}')})",
        "if fp0 >= 0.0:",  # f' rises: f'(0) ≥ 0 means γ = 0
        f"    return {total(lambda i: f'a{i} * {1.0 / lam[i]!r}')}",
        f"fp1 = -({total(lambda i: f'a{i} * {c[i]!r}')})",
        "if fp1 <= 0.0:",  # f'(1) ≤ 0: γ = 1, where every d_i = 1
        f"    return {total(lambda i: f'a{i}')}",
        "lo, hi = 0.0, 1.0",
        "g = fp0 / (fp0 - fp1)",
        f"for _ in range({_NEWTON_ITER}):",
        *(f"    d{i} = {lam[i]!r} + g * {c[i]!r}" for i in idx),
        *(f"    b{i} = a{i} * {c[i]!r} / (d{i} * d{i})" for i in idx),
        f"    fp = -({total(lambda i: f'b{i}')})",
        f"    fpp = 2.0 * ({total(lambda i: f'b{i} * {c[i]!r} / d{i}')})",
        "    if fp < 0.0:",
        "        lo = g",
        "    elif fp > 0.0:",
        "        hi = g",
        "    gn = g - fp / fpp if fpp > 0.0 else 0.5 * (lo + hi)",
        "    if not lo <= gn <= hi:",
        "        gn = 0.5 * (lo + hi)",
        f"    if abs(gn - g) <= {4.0 * _EPS!r} or hi - lo <= {4.0 * _EPS!r}:",
        "        g = gn",
        "        break",
        "    g = gn",
        f"return {total(lambda i: f'a{i} / ({lam[i]!r} + g * {c[i]!r})')}",
    ]
    args = ", ".join(f"w{i}" for i in idx)
    return f"def {name}({args}):\n" + "\n".join(f"    {line}" for line in body) + "\n"


def observe_source(
    model: EstimatorModel,
    T: np.ndarray,
    lam: tuple[float, ...] | None,
    *,
    offset_tail: float,
    b_upper: float,
    b_lower: float,
) -> tuple[str, np.ndarray]:
    """Source of ``observe(self, u, y1) -> B̂``, and the basis ``V`` of its state (``θ = V ϑ``).

    :param model: the estimator's matrices.
    :param T: the norm's diagonalising map; ``lam`` its generalised eigenvalues (two
        ellipsoids), or None for one ellipsoid (``‖x‖_c = |T x|``).
    :param offset_tail: the offset used past the end of the table ``offset`` of
        :func:`offset_table` that the function reads.
    :param b_upper: ``B̄`` in effect (nominal → backup at ``B̂ ≥ B̄``).
    :param b_lower: ``B_`` in effect (backup → nominal at ``B̂ ≤ B_``).
    """
    n = model.n
    n2 = 2 * n
    V = _modal_basis(model.Phi)
    Vinv = np.linalg.inv(V)
    step = np.hstack([Vinv @ model.Phi @ V, Vinv @ model.G])
    # V⁻¹ Φ V is diagonal up to rounding: dropping that noise saves its terms.
    step[:, :n2][np.abs(step[:, :n2]) < 1e-15 * np.abs(step[:, :n2]).max()] = 0.0
    theta = [f"t{i}" for i in range(n2)]
    new = [f"q{i}" for i in range(n2)]
    body = [f"{', '.join(theta)}, y0, k = self._state"]
    body += [
        f"{q} = {_linear(row, [*theta, 'y0', 'y1', 'u'])}" for q, row in zip(new, step, strict=True)
    ]
    for v in range(model.M.shape[0] // n):
        p = [f"p{v}_{i}" for i in range(n)]
        if lam is None:
            rows, norm = T, [f"f = {' + '.join(f'{pi} * {pi}' for pi in p)}"]
        elif n == 2:
            form = PairForm.of(lam)
            rows, norm = form.D @ T, _pair_lines(p[0], p[1], form)
        else:  # no closed form: the bracketed Newton of newton_source, defined first
            rows, norm = T, [f"f = pair_min({', '.join(p)})"]
        W = rows @ model.M[v * n : (v + 1) * n] @ V
        body += [f"{pi} = {_linear(row, new)}" for pi, row in zip(p, W, strict=True)]
        body += norm
        body += ["worst = f"] if v == 0 else ["if f > worst:", "    worst = f"]
    body += [
        "k += 1",
        "try:",
        "    b = sqrt(worst) + offset[k]",
        "except IndexError:",  # past the table (costs nothing until raised)
        f"    b = sqrt(worst) + {offset_tail!r}",
        # NaN and inf fail this test; the state is left as it was.
        "if not b < inf:",
        "    raise InvalidStateError(",
        "        f'B_hat = {b} is not finite: measured output y = {y1!r}, applied u = {u!r}'",
        "    )",
        f"self._state = ({', '.join(new)}, y1, k)",
        "self.b_hat = b",
        f"self.backup = b > {b_lower!r} if self.backup else b >= {b_upper!r}",
        "return b",
    ]
    source = "def observe(self, u, y1):\n" + "\n".join(f"    {line}" for line in body) + "\n"
    if lam is not None and n > 2:
        source = newton_source(lam) + "\n\n" + source
    return source, V


class ScalarShield:
    """The state machine of ``ShieldCore(num_envs=1)`` in floats; build with :meth:`from_core`.

    ``observe(u, y_next) -> B̂`` is the generated function (see the module docstring): it
    advances the estimator with the applied ``u`` and the new sample ``y_next``, then updates
    ``b_hat`` and ``backup``. It raises :class:`InvalidStateError` when ``B̂`` is not finite
    (a NaN or infinite measurement), like the numpy core.
    """

    observe: Callable[[float, float], float]
    source: str

    def __init__(self, core: ShieldCore, T: np.ndarray, lam: tuple[float, ...] | None) -> None:
        model = core.model
        self._offsets, tail = offset_table(model)
        self.source, self.basis = observe_source(
            model,
            T,
            lam,
            offset_tail=tail,
            b_upper=core.margin.b_upper,
            b_lower=core.margin.b_lower,
        )
        self._compile()
        self._n2 = 2 * model.n
        self._eps0 = model.eps0_bound
        self._lower = core.margin.b_lower
        self.reset(0.0)

    def _compile(self) -> None:
        scope = {
            "sqrt": math.sqrt,
            "inf": math.inf,
            "offset": self._offsets,
            "InvalidStateError": InvalidStateError,
        }
        exec(compile(self.source, "<shields.fastpath.ScalarShield.observe>", "exec"), scope)
        self.observe = MethodType(scope["observe"], self)

    def __getstate__(self) -> dict[str, object]:
        state = self.__dict__.copy()
        del state["observe"]  # generated code does not pickle; it is rebuilt from ``source``
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._compile()

    @classmethod
    def from_core(cls, core: ShieldCore) -> ScalarShield | None:
        """The kernel for ``core``'s certificate, or None for three or more ellipsoids."""
        diag = core.certificate.composite.diagonal_form()
        if diag is None:
            return None
        T, lam = diag
        return cls(core, T, None if lam is None else tuple(float(v) for v in lam))

    @property
    def y(self) -> float:
        """The latest measured output ``y_k``."""
        return self._state[self._n2]

    @property
    def theta(self) -> np.ndarray:
        """The filter state ``θ`` (the kernel keeps it in the basis ``V``: ``θ = V ϑ``)."""
        return self.basis @ np.array(self._state[: self._n2])

    def reset(self, y0: float) -> None:
        """Start afresh (``θ = 0``) with the first measurement ``y0``."""
        y0 = float(y0)
        if not math.isfinite(y0):
            raise InvalidStateError(f"the first measured output y0 = {y0!r} is not finite")
        self._state = (0.0,) * self._n2 + (y0, 0)  # ϑ, y_k, k
        self.b_hat = self._eps0 - 1.0
        self.backup = self.b_hat > self._lower


class BatchOfOne:
    """The numpy core behind the scalar interface of :class:`ScalarShield` (any norm)."""

    def __init__(self, core: ShieldCore) -> None:
        self.core = core
        self._u = np.zeros(1)
        self._y = np.zeros(1)

    @property
    def y(self) -> float:
        return float(self.core.y[0])

    @property
    def theta(self) -> np.ndarray:
        return self.core.estimator.theta[0].copy()

    @property
    def b_hat(self) -> float:
        return float(self.core.b_hat[0])

    @property
    def backup(self) -> bool:
        return bool(self.core.backup[0])

    def reset(self, y0: float) -> None:
        self.core.reset(np.array([y0]))

    def observe(self, u: float, y_next: float) -> float:
        self._u[0], self._y[0] = u, y_next
        return float(self.core.observe(self._u, self._y)[0])
