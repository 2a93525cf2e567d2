"""The clairvoyant optima of a comparison's evaluation episodes (the anchor of its loss ratios).

:func:`oracle_returns` asks ``agents.comparison.clairvoyant.clairvoyant_returns(env_kwargs, seeds,
*,
certified)`` for the best return a safe policy could reach on each evaluation episode, once
under the constraint set (``clairvoyant``) and once inside the certified set Ω_c
(``clairvoyant_certified``), and caches them in ``DIR/oracles.json`` (keyed by the env's
arguments and the seeds). If the optimum is not available or fails, the summary says so and
leaves the loss ratios out; the comparison's results are kept either way.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.comparison.summary import ORACLES, empty_oracles
from agents.training.config import RunConfig
from shields.fileio import read_json, write_json

OracleFn = Callable[..., list[float]]


def default_oracle_fn() -> OracleFn:
    """``agents.comparison.clairvoyant.clairvoyant_returns``, imported when first needed."""
    from agents.comparison.clairvoyant import clairvoyant_returns

    return clairvoyant_returns


def oracle_returns(
    out: Path, config: RunConfig, oracle_fn: OracleFn | None, log: Callable[[str], None]
) -> dict[str, Any]:
    """The clairvoyant optima on ``config.eval_seeds`` (cached in ``out/oracles.json``).

    :param out: the results folder.
    :param config: any run of the comparison (gives the env and the evaluation seeds).
    :param oracle_fn: ``clairvoyant_returns(env_kwargs, seeds, *, certified)`` (None: the
        one of :mod:`agents.comparison.clairvoyant`).
    :param log: receives a message if the optimum is not available.
    :return: the summary's ``oracles`` entry.
    """
    env_kwargs = dict(config.env_kwargs)
    if config.max_episode_steps is not None:
        env_kwargs["max_episode_steps"] = config.max_episode_steps
    key = {"env_kwargs": env_kwargs, "seeds": config.eval_seeds}
    path = out / "oracles.json"
    try:
        cached = read_json(path)
        if cached.get("key") == key:
            return cached["oracles"]
    except (FileNotFoundError, ValueError, AttributeError):
        pass
    try:
        fn = oracle_fn if oracle_fn is not None else default_oracle_fn()
        result: dict[str, Any] = {}
        for name in ORACLES:
            values = [
                float(v) for v in fn(env_kwargs, config.eval_seeds, certified="certified" in name)
            ]
            result[name] = {"eval_return_mean": sum(values) / len(values), "per_seed": values}
    except ImportError as exc:
        log(f"clairvoyant optimum not available ({exc}); loss ratios left out")
        return empty_oracles(f"not available: {exc}")
    except Exception as exc:  # an oracle failure must not lose the comparison's results
        log(f"clairvoyant optimum failed ({type(exc).__name__}: {exc}); loss ratios left out")
        return empty_oracles(f"failed: {type(exc).__name__}: {exc}")
    write_json(path, {"key": key, "oracles": result})
    return result
