"""Backend dispatch: the local backend runs every task once and reports failures as values;
the Ray backend without Ray and an unknown backend fail with a clear error."""

from __future__ import annotations

import sys

import pytest

from agents import backends
from agents.errors import AgentError, AgentInputError, MissingExtraError


def _square_or_fail(task: int, queue: object) -> int:
    if task < 0:
        raise RuntimeError(f"negative task {task}")
    return task * task


def test_local_backend_in_process_yields_every_result_and_failures_as_values() -> None:
    out = dict(backends.run_tasks(_square_or_fail, [3, -1, 4], backend="local", workers=1))
    assert out[0] == 9 and out[2] == 16
    assert isinstance(out[1], RuntimeError) and "negative task -1" in str(out[1])


def test_local_backend_rejects_zero_workers() -> None:
    with pytest.raises(AgentInputError, match="--workers must be an integer >= 1, got 0"):
        list(backends.run_local(_square_or_fail, [1, 2], workers=0))


def test_missing_ray_gives_install_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError
    with pytest.raises(MissingExtraError, match=r"pip install -e '\.\[ray\]'") as err:
        backends.run_tasks(lambda task, q: task, [1], backend="ray")
    assert isinstance(err.value, ImportError) and isinstance(err.value, AgentError)


def test_unknown_backend_is_rejected() -> None:
    with pytest.raises(
        AgentInputError, match=r"backend must be one of \['local', 'ray'\], got 'dask'"
    ):
        backends.run_tasks(lambda task, q: task, [1], backend="dask")
