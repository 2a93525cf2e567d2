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

import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from agents.comparison.summary import ORACLES, empty_oracles
from agents.progress import figures
from agents.training.config import RunConfig
from shields.fileio import read_json, write_json

OracleFn = Callable[..., list[float]]
#: Episodes per task handed to a solving process; ``oracles.json`` is written after each.
TASK = 5
#: Seconds between two progress lines (done/total, rate, ETA); a last one when all is solved.
LINE_S = 30.0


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
    ``out/oracles.json`` (only the episodes not there yet are solved; the file is written
    after every :data:`TASK` episodes, so an interrupted comparison keeps what was solved; a
    progress line with the rate and the ETA every :data:`LINE_S` seconds).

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
        missing = {n: [s for s in seeds if str(s) not in known[n]] for n in ORACLES}
        total = sum(map(len, missing.values()))
        parallel = oracle_fn is None and workers > 1 and total > 1
        started = last_line = time.perf_counter()
        done = 0
        for name, chunk, values in _solved(fn, env_kwargs, missing, workers if parallel else 1):
            known[name].update({str(s): float(v) for s, v in zip(chunk, values, strict=True)})
            write_json(path, {"key": key, "per_episode": known})  # kept if interrupted
            done += len(chunk)
            now = time.perf_counter()
            if now - last_line >= LINE_S or done == total:
                last_line = now
                log("clairvoyant optima: " + figures(done, total, now - started, "episodes"))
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


def _solved(
    fn: OracleFn, env_kwargs: dict[str, Any], missing: dict[str, list[int]], workers: int
) -> Iterator[tuple[str, list[int], list[float]]]:
    """``(oracle, seeds, optima)`` for every :data:`TASK` episodes of ``missing`` (oracle ->
    its unsolved seeds), as each is
    solved: in this process for one worker, else in one pool of ``workers`` spawned processes
    (each episode's optimum does not depend on the others, so the order does not matter)."""
    tasks = [
        (name, mine[i : i + TASK])
        for name, mine in missing.items()
        for i in range(0, len(mine), TASK)
    ]
    if workers <= 1:
        for name, chunk in tasks:
            yield name, chunk, _solve(fn, env_kwargs, chunk, "certified" in name)
        return
    import concurrent.futures as cf
    import multiprocessing as mp

    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {
            pool.submit(_solve, fn, env_kwargs, chunk, "certified" in name): (name, chunk)
            for name, chunk in tasks
        }
        for future in cf.as_completed(futures):
            name, chunk = futures[future]
            yield name, chunk, future.result()


def _solve(
    fn: OracleFn, env_kwargs: dict[str, Any], seeds: list[int], certified: bool
) -> list[float]:
    return [float(v) for v in fn(env_kwargs, seeds, certified=certified)]
