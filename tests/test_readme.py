"""The README's examples run, in order, so they cannot rot.

Python blocks are executed; shell blocks that call ``safe-exo`` are run as written. Three
shell blocks are not run here, each for a stated reason: the set-up commands (they are what
CI itself runs), the default comparison (minutes long; ``tests/agents/test_compare.py`` runs
it reduced) and the full benchmark suite (``tests/benchmarks`` runs it reduced).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
NOT_RUN = {
    "scripts/setup.sh": "the set-up commands are what .ci/run executes",
    "python -m benchmarks": "the full suite takes minutes; tests/benchmarks runs it reduced",
}


def blocks() -> list[tuple[str, str]]:
    return re.findall(r"```(\w+)\n(.*?)```", README.read_text(), flags=re.S)


def _safe_exo() -> str:
    return str(Path(sys.executable).with_name("safe-exo"))


def test_readme_examples_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "agents").mkdir()  # the README's paths, relative to a checkout
    (tmp_path / "agents" / "examples").symlink_to(ROOT / "agents" / "examples")
    monkeypatch.chdir(tmp_path)
    ran = {"python": 0, "bash": 0}
    for lang, code in blocks():
        if lang == "python":
            exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
            ran["python"] += 1
        elif lang == "bash":
            if any(marker in code for marker in NOT_RUN):
                continue
            for line in code.strip().splitlines():
                argv = shlex.split(line, comments=True)
                assert argv[0] == "safe-exo", f"unexpected README command {line!r}"
                if argv[1] == "compare":
                    continue  # reason in the module docstring
                proc = subprocess.run(
                    [_safe_exo(), *argv[1:]],
                    capture_output=True,
                    text=True,
                    env={**os.environ, "MPLBACKEND": "Agg"},
                    timeout=600,
                )
                assert proc.returncode == 0, proc.stderr[-2000:]
                ran["bash"] += 1
    assert ran["python"] >= 2 and ran["bash"] >= 3


def test_setup_commands_match_ci() -> None:
    """The README's test command is exactly what .ci/run executes."""
    setup = next(code for lang, code in blocks() if lang == "bash" and "scripts/setup.sh" in code)
    test_cmd = setup.strip().splitlines()[1].split("#")[0].strip()
    assert test_cmd in (ROOT / ".ci" / "run").read_text()


def _table(name: str) -> list[list[str]]:
    """The rows of the README table between ``<!-- name:begin -->`` and ``<!-- name:end -->``."""
    text = README.read_text()
    body = text.split(f"<!-- {name}:begin -->")[1].split(f"<!-- {name}:end -->")[0]
    lines = [line.strip() for line in body.strip().splitlines()]
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]


@pytest.mark.parametrize(
    ("name", "space"), [("env-observation", "observation_space"), ("env-action", "action_space")]
)
def test_readme_env_tables_agree_with_the_spaces(name: str, space: str) -> None:
    import gymnasium as gym
    import numpy as np

    import safe_exo_env  # noqa: F401  (registers SafeExo-v0)

    box = getattr(gym.make("SafeExo-v0"), space)
    rows = _table(name)
    assert [int(r[0]) for r in rows] == list(range(box.shape[0]))
    np.testing.assert_allclose([float(r[2]) for r in rows], box.low, rtol=1e-6)
    np.testing.assert_allclose([float(r[3]) for r in rows], box.high, rtol=1e-6)
