"""The single-env kernel of :class:`shields.core.ShieldCore`, in Python floats.

A Gymnasium step of ``SafeExo-v0`` costs about ten microseconds, and numpy spends about one
per call on tiny arrays, so a batch-of-one pass through the numpy core would cost several
env steps. This kernel does the same arithmetic with the same precomputed model:

* one matmul per step gives both the new filter state and every vertex estimate, already
  in the coordinates that diagonalise the composite norm: ``[θ'; W θ'] = S [θ; y_k; y_{k+1}; u]``
  with ``S = [[Φ, G], [T M Φ, T M G]]``;
* the composite norm of each vertex estimate then takes a closed form (one ellipsoid, or two
  ellipsoids in the plane) in plain floats.

It is used only when such a closed form exists; otherwise the wrapper runs the numpy core.
The tests check it against the numpy core step by step.
"""

from __future__ import annotations

import math

import numpy as np

from shields.core import ShieldCore
from shields.norms import pair_constants, pair_norm_squared


class ScalarShield:
    """Same state machine as ``ShieldCore(num_envs=1)``; build with :meth:`from_core`."""

    def __init__(self, core: ShieldCore, T: np.ndarray, pair: tuple[float, float] | None) -> None:
        model = core.model
        n, nv = model.n, core.certificate.plant.n_vertices
        step = np.hstack([model.Phi, model.G])  # θ' = step @ [θ; y_k; y_{k+1}; u]
        W = np.vstack([T @ model.M[i * n : (i + 1) * n] for i in range(nv)])
        n2, width = 2 * n, step.shape[1]
        # Output layout [θ'; (3 slots for y_k, y_{k+1}, u); W θ']: its head is the next
        # step's input, so two alternating buffers need no copy of θ.
        S = np.zeros((width + nv * n, width))
        S[:n2] = step
        S[width:] = W @ step
        self._S = S
        self._bufs = (np.zeros(S.shape[0]), np.zeros(S.shape[0]))
        self._cur = 0
        self._n2, self._width, self._n, self._nv = n2, width, n, nv
        self._pair = None if pair is None else pair_constants(np.array(pair))
        self._k, self._u_lim = core.certificate.k, core.certificate.u_max
        self._decay, self._eps0 = model.decay, model.eps0_bound
        self._foh = model.foh_table.tolist()
        self._last = len(self._foh) - 1
        self._k_step = 0
        self._upper, self._lower = core.margin.b_upper, core.margin.b_lower
        self.always_backup = core.always_backup
        self.y = 0.0
        self.b_hat = 0.0
        self.backup = True
        self._t_decay = 1.0

    @classmethod
    def from_core(cls, core: ShieldCore) -> ScalarShield | None:
        """The kernel for ``core``'s certificate, or None when its norm has no closed form."""
        diag = core.certificate.composite.diagonal_form()
        if diag is None:
            return None
        T, lam = diag
        if lam is None:
            return cls(core, T, None)
        if len(lam) != 2:
            return None
        return cls(core, T, (float(lam[0]), float(lam[1])))

    def reset(self, y0: float) -> None:
        self._bufs[0][:] = 0.0
        self._bufs[1][:] = 0.0
        self.y = float(y0)
        self._t_decay = 1.0
        self._k_step = 0
        self.backup = True
        self.b_hat = self._eps0 - 1.0
        self._switch()

    def decide(self, u_proposed: float) -> tuple[float, bool, bool]:
        """``(u_applied, backup_used, proposal_valid)``; NaN compares false, so it is invalid."""
        lim = self._u_lim
        valid = -lim <= u_proposed <= lim
        if self.backup or not valid or self.always_backup:
            u = self._k * self.y
            return (lim if u > lim else -lim if u < -lim else u), True, valid
        return u_proposed, False, valid

    def observe(self, u: float, y_next: float) -> float:
        cur = self._bufs[self._cur]
        self._cur ^= 1
        nxt = self._bufs[self._cur]
        n2, width = self._n2, self._width
        cur[n2] = self.y
        cur[n2 + 1] = y_next
        cur[n2 + 2] = u
        np.dot(self._S, cur[:width], out=nxt)
        z = nxt[width:].tolist()
        self.y = y_next
        pair = self._pair
        worst = 0.0
        if pair is None:
            n = self._n
            for i in range(0, len(z), n):
                worst = max(worst, sum(v * v for v in z[i : i + n]))
        else:
            it = iter(z)
            for w1, w2 in zip(it, it, strict=True):
                f = pair_norm_squared(w1, w2, pair)
                if f > worst:
                    worst = f
        td = self._t_decay = self._t_decay * self._decay
        k = self._k_step = self._k_step + 1
        d = self._foh[k] if k < self._last else self._foh[-1]
        self.b_hat = math.sqrt(worst) + td * self._eps0 + d - 1.0
        self._switch()
        return self.b_hat

    def _switch(self) -> None:
        if self.backup:
            self.backup = self.b_hat > self._lower
        else:
            self.backup = self.b_hat >= self._upper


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
    def b_hat(self) -> float:
        return float(self.core.b_hat[0])

    @property
    def backup(self) -> bool:
        return bool(self.core.backup[0])

    def reset(self, y0: float) -> None:
        self.core.reset(np.array([y0]))

    def decide(self, u_proposed: float) -> tuple[float, bool, bool]:
        self._u[0] = u_proposed
        u, backup, valid = self.core.decide(self._u)
        return float(u[0]), bool(backup[0]), bool(valid[0])

    def observe(self, u: float, y_next: float) -> float:
        self._u[0], self._y[0] = u, y_next
        return float(self.core.observe(self._u, self._y)[0])
