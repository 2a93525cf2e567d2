"""How the multipliers of the ``ppo_lag`` and ``cppo_pid`` arms were chosen: candidates under
the protocol, on tuning seeds and episodes that no comparison reports.

Run ``python -m benchmarks.tune_lagrangian [--seeds K] [--workers W] [--out DIR] [--options A,B]
[--eval-episodes N]`` from the repository root (:func:`benchmarks.bench_options.main`). Each
arm gets the tuning budget of every other learner (:mod:`benchmarks.tune_ppo` for PPO's
settings, :mod:`benchmarks.bench_options` for the shield's): three candidates, OmniSafe's
defaults among them, on the tuning seeds ``1000..`` and the tuning episodes ``20000..``, with
the PPO settings of ``agents/hyperparams/ppo.yml`` and the default cost limit d = 0.

The rule, fixed before the runs: a constrained learner is judged on its constraint first. The
candidate with the lowest mean evaluation cost per episode is taken; when more than one reach
d, the one with the best return among them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from benchmarks import bench_options
from benchmarks.bench_options import Option


def _ppo_lag(what: str, **entry: object) -> Option:
    return Option("ppo_lag", what, overrides={"ppo_lag": dict(entry)})


def _cppo_pid(what: str, scale: float) -> Option:
    # OmniSafe's CPPOPID gains, scaled together so that the candidates differ in how hard
    # the multiplier reacts, not in its shape
    gains = {
        k: round(g * scale, 9) for k, g in (("pid_kp", 0.1), ("pid_ki", 0.01), ("pid_kd", 0.01))
    }
    return Option("cppo_pid", what, overrides={"cppo_pid": gains})


#: candidate name -> the arm with these multiplier settings (over the YAML's entry).
CANDIDATES: dict[str, Option] = {
    "ppo_lag_lr_0.035": _ppo_lag("λ by Adam, lr 0.035 (OmniSafe's PPOLag)", lambda_lr=0.035),
    "ppo_lag_lr_0.01": _ppo_lag("λ by Adam, lr 0.01", lambda_lr=0.01),
    "ppo_lag_lr_0.1": _ppo_lag("λ by Adam, lr 0.1", lambda_lr=0.1),
    "cppo_pid_x1": _cppo_pid("PID gains Kp 0.1, Ki 0.01, Kd 0.01 (OmniSafe's CPPOPID)", 1.0),
    "cppo_pid_x0.3": _cppo_pid("PID gains x 0.3", 0.3),
    "cppo_pid_x3": _cppo_pid("PID gains x 3", 3.0),
}


def choose(rows: Mapping[str, Mapping[str, Any]], *, cost_limit: float = 0.0) -> str:
    """The candidate the module's rule takes from one arm's rows of the table.

    :param rows: option name -> its row of :func:`benchmarks.bench_options.run`
        (``eval_cost_mean``, ``return_mean``).
    :param cost_limit: d, the arm's cost limit per episode.
    :return: the name of the lowest mean evaluation cost; among those at or below d, the best
        return.
    :raises ValueError: for no rows, or a row without its evaluation cost.
    """
    if not rows:
        raise ValueError("rows must hold at least one candidate, got none")
    missing = [name for name, row in rows.items() if row.get("eval_cost_mean") is None]
    if missing:
        raise ValueError(f"rows {missing} have no eval_cost_mean; re-run them with this code")
    feasible = [name for name, row in rows.items() if row["eval_cost_mean"] <= cost_limit]
    if feasible:
        return max(feasible, key=lambda name: rows[name]["return_mean"])
    return min(rows, key=lambda name: rows[name]["eval_cost_mean"])


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m benchmarks.tune_lagrangian [--seeds K] [--workers W] [--out DIR] ...``.

    :param argv: the arguments (None: ``sys.argv``).
    """
    bench_options.main(argv, table=CANDIDATES, description=__doc__.splitlines()[0])


if __name__ == "__main__":
    main()
