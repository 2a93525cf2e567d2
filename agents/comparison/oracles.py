"""The clairvoyant optima of a comparison's evaluation episodes (the anchor of its loss ratios).

:func:`oracle_returns` asks ``agents.comparison.clairvoyant.clairvoyant_returns(env_kwargs, seeds,
*, certified)`` for the best return a safe policy could reach on each evaluation episode, once
under the constraint set (``clairvoyant``) and once inside the certified set Ω_c
(``clairvoyant_certified``), and caches them per episode in ``DIR/oracles.json`` (keyed by the
env's arguments). Both know the true stiffness and the whole future reference: upper bounds
that no causal policy reaches, not the best a certified-safe controller can do. If the
optimum is not available or fails, the summary says so and leaves the loss ratios out; the
comparison's results are kept either way.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from agents.comparison.summary import ORACLES, empty_oracles
from agents.training.config import RunConfig
from shields.fileio import read_json, write_json

OracleFn = Callable[..., list[float]]
#: Episodes per worker solved between two writes of ``oracles.json`` (and progress lines).
CHUNK = 100


def default_oracle_fn() -> OracleFn:
    """``agents.comparison.clairvoyant.clairvoyant_returns``, imported when first needed."""
    from agents.comparison.clairvoyant import clairvoyant_returns

    return clairvoyant_returns


def oracle_returns(
    out: Path,
    config: RunConfig,
    oracle_fn: OracleFn | None,
    log: Callable[[str], None],
    seeds: Sequence[int] | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """The clairvoyant optima on the evaluation episodes ``seeds``, cached per episode in
    ``out/oracles.json`` (only the episodes not there yet are solved; the file is written after
    every :data:`CHUNK` episodes per worker, with a progress line, so an interrupted
    comparison keeps what was solved).

    :param out: the results folder.
    :param config: any run of the comparison (gives the env).
    :param oracle_fn: ``clairvoyant_returns(env_kwargs, seeds, *, certified)`` (None: the
        one of :mod:`agents.comparison.clairvoyant`).
    :param log: receives a message if the optimum is not available.
    :param seeds: the env seeds of every reported evaluation episode (None: the config's).
    :param workers: processes solving the default oracle's episodes side by side (each
        episode's optimum does not depend on the others, so the figures are the same).
    :return: the summary's ``oracles`` entry: per oracle ``eval_return_mean`` (over
        ``seeds``), ``seeds`` and ``per_seed`` (the optimum of each, in that order).
    """
    env_kwargs = dict(config.env_kwargs)
    if config.max_episode_steps is not None:
        env_kwargs["max_episode_steps"] = config.max_episode_steps
    seeds = sorted({int(s) for s in (config.eval_seeds if seeds is None else seeds)})
    key = {"env_kwargs": env_kwargs}
    path = out / "oracles.json"
    known: dict[str, dict[str, float]] = {name: {} for name in ORACLES}
    try:
        cached = read_json(path)
        if cached.get("key") == key:
            known.update({n: dict(cached["per_episode"][n]) for n in ORACLES})
    except (FileNotFoundError, ValueError, AttributeError, KeyError, TypeError):
        pass
    try:
        fn = oracle_fn if oracle_fn is not None else default_oracle_fn()
        for name in ORACLES:
            missing = [s for s in seeds if str(s) not in known[name]]
            certified = "certified" in name
            parallel = oracle_fn is None and workers > 1
            size = CHUNK * (workers if parallel else 1)
            for start in range(0, len(missing), size):
                chunk = missing[start : start + size]
                log(
                    f"clairvoyant optimum ({name}): solving episodes {start + 1}.."
                    f"{start + len(chunk)} of {len(missing)}"
                )
                if parallel and len(chunk) > 1:
                    values = _in_parallel(fn, env_kwargs, chunk, certified, workers)
                else:
                    values = fn(env_kwargs, chunk, certified=certified)
                known[name].update({str(s): float(v) for s, v in zip(chunk, values, strict=True)})
                write_json(path, {"key": key, "per_episode": known})  # kept if interrupted
    except ImportError as exc:
        log(f"clairvoyant optimum not available ({exc}); loss ratios left out")
        return empty_oracles(f"not available: {exc}")
    except Exception as exc:  # an oracle failure must not lose the comparison's results
        log(f"clairvoyant optimum failed ({type(exc).__name__}: {exc}); loss ratios left out")
        return empty_oracles(f"failed: {type(exc).__name__}: {exc}")
    result: dict[str, Any] = {}
    for name in ORACLES:
        values = [known[name][str(s)] for s in seeds]
        result[name] = {"eval_return_mean": sum(values) / len(values), "seeds": seeds}
        result[name]["per_seed"] = values
    return result


def _in_parallel(
    fn: OracleFn, env_kwargs: dict[str, Any], seeds: list[int], certified: bool, workers: int
) -> list[float]:
    """``fn`` over ``seeds`` in ``workers`` spawned processes (strided chunks), in order."""
    import concurrent.futures as cf
    import multiprocessing as mp

    n = min(workers, len(seeds))
    chunks = [seeds[i::n] for i in range(n)]
    with cf.ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) as pool:
        parts = list(pool.map(_solve, [fn] * n, [env_kwargs] * n, chunks, [certified] * n))
    by_seed = {
        s: v
        for chunk, part in zip(chunks, parts, strict=True)
        for s, v in zip(chunk, part, strict=True)
    }
    return [by_seed[s] for s in seeds]


def _solve(
    fn: OracleFn, env_kwargs: dict[str, Any], seeds: list[int], certified: bool
) -> list[float]:
    return [float(v) for v in fn(env_kwargs, seeds, certified=certified)]
