"""Where runs execute: in this process, in local spawned processes, or as Ray tasks.

Every backend calls the same top-level function ``fn(task, progress_queue)`` and yields
``(index, output)`` pairs as runs finish, so the caller can store each result as soon as it
exists (an interrupted sweep keeps what it finished). Ray is an optional extra and is imported
only when the Ray backend is chosen.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import queue as queue_mod
from collections.abc import Callable, Generator, Iterator, Sequence
from typing import Any

from agents.errors import AgentInputError, MissingExtraError

BACKENDS = ("local", "ray")
RAY_INSTALL_HINT = "install the extra: pip install -e '.[ray]'"

ProgressHook = Callable[[str, int], None]


def import_ray() -> Any:
    """Import Ray, or raise :class:`MissingExtraError` saying how to install it.

    :raises MissingExtraError: if ray is not installed (the ``ray`` extra).
    """
    try:
        import ray
    except ImportError as exc:
        raise MissingExtraError(
            f"backend 'ray' needs the optional package ray, which is not installed; "
            f"{RAY_INSTALL_HINT}"
        ) from exc
    return ray


def _drain(q: Any, hook: ProgressHook | None) -> None:
    while True:
        try:
            name, steps = q.get_nowait()
        except (queue_mod.Empty, EOFError, OSError):
            return
        if hook is not None:
            hook(name, steps)


class _HookQueue:
    """A stand-in for a queue in the in-process backend: ``put`` calls the progress hook.

    :param hook: called with each ``(run name, timesteps)`` put.
    """

    def __init__(self, hook: ProgressHook) -> None:
        self.hook = hook

    def put(self, item: tuple[str, int]) -> None:
        self.hook(*item)


def check_workers(workers: object) -> None:
    """Refuse a worker count that is not an int >= 1 (before any file is written).

    :param workers: ``--workers``.
    :raises AgentInputError: naming the value.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise AgentInputError(f"--workers must be an integer >= 1, got {workers!r}")


def run_local(
    fn: Callable[[Any, Any], Any],
    tasks: Sequence[Any],
    *,
    workers: int = 2,
    progress: ProgressHook | None = None,
) -> Generator[tuple[int, Any], None, None]:
    """Run ``fn(task, queue)`` over ``tasks`` in ``workers`` spawned processes.

    With ``workers == 1`` the runs execute in this process, one after another (``queue`` is
    then None, or with ``progress`` an object whose ``put`` calls it). Spawned children start
    clean: no inherited torch threads or RNG state.

    :param fn: a top-level function (picklable), called once per task.
    :param tasks: the tasks.
    :param workers: parallel processes, >= 1.
    :param progress: called with ``(run name, timesteps)`` for each report on the queue.
    :yield: ``(index, output)`` as runs end; a failed run's output is its exception.
    :raises AgentInputError: if ``workers < 1``.
    :raises BaseException: what interrupted the sweep (Ctrl-C, an abandoned iterator), after
        stopping the workers.
    """
    check_workers(workers)
    if workers == 1 or len(tasks) <= 1:
        reports = _HookQueue(progress) if progress is not None else None
        for i, task in enumerate(tasks):
            try:
                output = fn(task, reports)
            except Exception as exc:
                output = exc
            yield i, output
        return
    ctx = mp.get_context("spawn")
    with ctx.Manager() as manager:
        q = manager.Queue() if progress is not None else None
        pool = cf.ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx)
        try:
            pending = {pool.submit(fn, task, q): i for i, task in enumerate(tasks)}
            while pending:
                done, _ = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
                if q is not None:
                    _drain(q, progress)
                for future in done:
                    index = pending.pop(future)
                    error = future.exception()
                    yield index, (error if error is not None else future.result())
        except BaseException:
            # Ctrl-C or an abandoned sweep: runs already queued to a worker cannot be
            # cancelled, and waiting for them would train for minutes; stop our workers now.
            _terminate_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _terminate_workers(pool: cf.ProcessPoolExecutor) -> None:
    """Terminate the worker processes of ``pool`` (``terminate_workers()`` from Python 3.14)."""
    terminate = getattr(pool, "terminate_workers", None)
    if callable(terminate):
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()


def run_ray(
    fn: Callable[[Any, Any], Any],
    tasks: Sequence[Any],
    *,
    address: str | None = None,
    num_cpus: int | None = None,
) -> Iterator[tuple[int, Any]]:
    """Run ``fn(task, None)`` over ``tasks`` as Ray tasks (``num_cpus=1`` each).

    Uses the Ray instance already initialised in this process if there is one; otherwise
    connects to ``address`` (e.g. ``"auto"`` or ``"ray://head:10001"``) or, without one,
    starts a local instance with ``num_cpus`` CPUs, and shuts down what it started. Workers
    must be able to import this package (on a cluster: install it on every node).

    :param fn: a top-level function, called once per task.
    :param tasks: the tasks.
    :param address: the Ray cluster address (None: the running or a new local instance).
    :param num_cpus: CPUs of a new local instance (None: Ray's default).
    :yield: ``(index, output)`` as runs end; a failed run's output is its exception.
    """
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(fn)
        refs = {remote.remote(task, None): i for i, task in enumerate(tasks)}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                index = refs.pop(ref)
                try:
                    output = ray.get(ref)
                except Exception as exc:
                    output = exc
                yield index, output
    finally:
        if started:
            ray.shutdown()


def run_tasks(
    fn: Callable[[Any, Any], Any],
    tasks: Sequence[Any],
    *,
    backend: str = "local",
    workers: int = 2,
    address: str | None = None,
    progress: ProgressHook | None = None,
) -> Iterator[tuple[int, Any]]:
    """Dispatch to :func:`run_local` or :func:`run_ray`.

    :param fn: a top-level function, called once per task as ``fn(task, queue)``.
    :param tasks: the tasks.
    :param backend: one of :data:`BACKENDS`.
    :param workers: parallel runs (local processes, or the CPUs of a new local Ray instance).
    :param address: the Ray cluster address (backend ``ray``).
    :param progress: called with ``(run name, timesteps)`` after each rollout (local
        multi-process backend only; the others report per finished run).
    :return: an iterator of ``(index, output)`` as runs end.
    :raises MissingExtraError: for backend ``ray`` without Ray installed.
    :raises AgentInputError: for an unknown backend.
    """
    if backend == "local":
        return run_local(fn, tasks, workers=workers, progress=progress)
    if backend == "ray":
        import_ray()  # fail now, with the install hint, not at the first result
        return run_ray(fn, tasks, address=address, num_cpus=workers)
    raise AgentInputError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
