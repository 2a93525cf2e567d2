"""``SafetyLoggerCallback``'s per-step totals against the rules of
:mod:`agents.training.metrics`, one
info at a time."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.errors import AgentInputError
from agents.training import metrics
from agents.training.callbacks import SafetyLoggerCallback


def _infos(rng: np.random.Generator, n: int, shielded: bool) -> list[dict[str, Any]]:
    infos: list[dict[str, Any]] = []
    for _ in range(n):
        info: dict[str, Any] = {"cost": float(rng.choice([0.0, 0.0, rng.random()]))}
        if rng.random() < 0.8:  # some envs report no violations at all
            names = ("force", "force_rate") if rng.random() < 0.5 else ("force", "actuator")
            info["violations"] = {k: rng.random() < 0.3 for k in names}
        if shielded:
            info["shield"] = {"overridden": np.bool_(rng.random() < 0.3)}
        if rng.random() < 0.1:
            info["episode"] = {
                "ep_task_return": float(rng.normal()),
                "ep_cost": float(rng.random()),
                "ep_violating_steps": int(rng.integers(5)),
            }
        infos.append(info)
    return infos


@pytest.mark.parametrize("shielded", [False, True])
def test_step_totals_equal_the_rules_applied_one_info_at_a_time(shielded) -> None:
    rng = np.random.default_rng(5)
    cb = SafetyLoggerCallback()
    cost, violating, interventions, by = 0.0, 0, 0, {}
    returns, costs, ep_violating = [], [], []
    for _ in range(60):
        infos = _infos(rng, 4, shielded)
        cb.locals = {"infos": infos}
        assert cb._on_step() is True
        for info in infos:
            c = metrics.step_cost(info)
            cost += c
            violating += int(c > 0.0)
            interventions += int(metrics.step_overridden(info))
            for name, hit in info.get("violations", {}).items():
                by[name] = by.get(name, 0) + int(bool(hit))
            if "episode" in info:
                returns.append(info["episode"]["ep_task_return"])
                costs.append(info["episode"]["ep_cost"])
                ep_violating.append(info["episode"]["ep_violating_steps"])
    roll = cb._rollout
    assert roll == {"cost": cost, "violating": violating, "interventions": interventions, "by": by}
    assert type(roll["violating"]) is int and type(roll["interventions"]) is int
    assert (shielded and interventions > 0) or (not shielded and interventions == 0)
    assert cb.episode_returns == returns and cb.episode_costs == costs
    assert cb.episode_violating_steps == ep_violating and len(returns) > 5
    assert list(cb._recent_returns) == returns[-cb.return_window :]


def test_a_bad_cost_is_refused() -> None:
    cb = SafetyLoggerCallback()
    cb.locals = {"infos": [{"cost": 0.5}, {"cost": float("nan")}]}
    with pytest.raises(AgentInputError, match=r"info\['cost'\] must be a finite float >= 0"):
        cb._on_step()
