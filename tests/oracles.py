"""An independent reference for the composite norm (19)-(21): the SDP of Hu & Lin.

``‖x‖_c² = min t`` subject to ``[[t, xᵀ], [x, Σ_j γ_j Q_j]] ⪰ 0``, ``γ`` in the simplex, solved
by Clarabel at tight tolerances. Used by the norm tests (as an oracle) and the norm benchmark
(as the baseline); it is far too slow for anything else.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import numpy as np

# Clarabel's dual residual stalls near 1e-10 on some instances: loosen step by step.
ORACLE_LADDER = ((1e-12, 1e-12), (1e-12, 1e-10), (1e-11, 1e-10), (1e-10, 1e-9))


def sdp_oracle(Q: Sequence[np.ndarray]) -> Callable[[np.ndarray], float]:
    """A compiled SDP evaluating ``‖x‖_c`` for one vector per call."""
    import cvxpy as cp

    n, N = Q[0].shape[0], len(Q)
    x = cp.Parameter(n)
    t, g = cp.Variable(), cp.Variable(N)
    block = cp.bmat(
        [
            [cp.reshape(t, (1, 1), order="C"), cp.reshape(x, (1, n), order="C")],
            [cp.reshape(x, (n, 1), order="C"), sum(g[j] * Q[j] for j in range(N))],
        ]
    )
    prob = cp.Problem(cp.Minimize(t), [block >> 0, g >= 0, cp.sum(g) == 1])

    def evaluate(v: np.ndarray) -> float:
        # absolute tolerances want t of order 1: scale by min_j ‖x‖_{Q_j} ≥ ‖x‖_c
        scale = min(float(np.sqrt(v @ np.linalg.solve(Qj, v))) for Qj in Q)
        x.value = v / scale
        for gap, feas in ORACLE_LADDER:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    prob.solve(
                        solver=cp.CLARABEL,
                        max_iter=500,
                        tol_gap_abs=gap,
                        tol_gap_rel=gap,
                        tol_feas=feas,
                        reduced_tol_gap_abs=1e-10,
                        reduced_tol_gap_rel=1e-10,
                        reduced_tol_feas=1e-9,
                    )
            except cp.error.SolverError:
                continue
            if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
                return scale * float(np.sqrt(t.value))
        raise RuntimeError(f"the SDP oracle failed at x = {v}")

    return evaluate
