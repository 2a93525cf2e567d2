"""The Ray backend runs the same runs as the local process pool, with the same results.

Skipped without the ``ray`` extra; the backend dispatch itself is tested in test_backends.py.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from agents.comparison import compare as cmp

ray = pytest.importorskip("ray", reason="the Ray backend needs the extra: pip install -e '.[ray]'")

OPTIONS = {
    "timesteps": 512,
    "n_envs": 2,
    "eval_episodes": 2,
    "progress": False,
    "overrides": {"n_steps": 128, "batch_size": 128, "n_epochs": 2},
    "max_episode_steps": 128,
    "env_kwargs": {"y_max": 0.05},  # a tight force limit: training cost is non-zero
    "checkpoint_freq": 0,
    "tensorboard": False,
}


def _strip_timing(out: Path) -> dict[str, dict]:
    runs = {}
    for path in sorted((out / "runs").glob("*.json")):
        result = json.loads(path.read_text())
        result.pop("timing")
        runs[path.stem] = result
    return runs


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_ray_results_match_local_process_pool(tmp_path: Path, local_ray) -> None:
    local = cmp.compare(["penalty"], [0, 1], out_dir=tmp_path / "local", workers=2, **OPTIONS)
    remote = cmp.compare(["penalty"], [0, 1], out_dir=tmp_path / "ray", backend="ray", **OPTIONS)
    assert ray.is_initialized()  # the backend used the running instance and left it alone
    local_runs, ray_runs = _strip_timing(tmp_path / "local"), _strip_timing(tmp_path / "ray")
    assert set(ray_runs) == {"penalty-seed0", "penalty-seed1"}
    assert min(r["train"]["cost_total"] for r in local_runs.values()) > 0
    # deterministic CPU training with one torch thread: identical figures, history included
    assert json.dumps(ray_runs, sort_keys=True) == json.dumps(local_runs, sort_keys=True)
    assert _without_speed(remote["arms"]) == _without_speed(local["arms"])


def _without_speed(obj: Any) -> Any:
    """``obj`` without its ``train_steps_per_s`` entries: wall-clock speed is the one figure
    allowed to differ between backends."""
    if isinstance(obj, dict):
        return {k: _without_speed(v) for k, v in obj.items() if k != "train_steps_per_s"}
    if isinstance(obj, list):
        return [_without_speed(v) for v in obj]
    return obj
