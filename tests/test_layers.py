"""The import layers of ``pyproject.toml``'s import-linter contracts: ``shields`` <-
``safe_exo_env`` <- ``agents``, ``benchmarks`` on top and imported by nothing (tests may), no
import cycle between the modules of a package. The packages keep them, and the contracts refuse
a tree that breaks them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT = (
    "import sys; from importlinter.cli import lint_imports_command; "
    "sys.exit(lint_imports_command())"
)


def _lint(where: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` with the project's contracts on the packages found at ``where``."""
    env = {**os.environ, "PYTHONPATH": str(where), "COLUMNS": "200"}
    command = [sys.executable, "-c", LINT, "--no-cache", "--config", str(ROOT / "pyproject.toml")]
    return subprocess.run(command, cwd=where, env=env, capture_output=True, text=True)


def test_the_packages_keep_their_layers_and_have_no_import_cycles() -> None:
    out = _lint(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout


def test_the_contracts_refuse_an_import_against_the_layers_and_a_cycle(tmp_path: Path) -> None:
    files = {
        "shields/core.py": "import safe_exo_env.env\n",
        "safe_exo_env/env.py": "import shields.core\n",
        "agents/a.py": "import agents.b\nimport benchmarks.bench\n",
        "agents/b.py": "import agents.a\n",
        "benchmarks/bench.py": "import agents.a\n",
        "safe_exo_env/config.py": "import safe_exo_env.schedules\n",
        "safe_exo_env/schedules.py": "import safe_exo_env.config\n",
        # an import for annotations only is never executed, so it closes no cycle
        "shields/a.py": "import shields.b\n",
        "shields/b.py": (
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import shields.a\n"
        ),
    }
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(exist_ok=True)
        (path.parent / "__init__.py").touch()
        path.write_text(text)
    out = _lint(tmp_path)
    assert out.returncode != 0
    assert "shields is not allowed to import safe_exo_env" in out.stdout
    assert "agents is not allowed to import benchmarks" in out.stdout
    assert "benchmarks is not allowed" not in out.stdout  # the top layer imports any other
    assert "No cycles are allowed in agents" in out.stdout
    assert "No cycles are allowed in safe_exo_env" in out.stdout
    assert "No cycles are allowed in shields" not in out.stdout


#: The redesign's budget: a module of a package is one concept, a few hundred lines at most.
MAX_MODULE_LINES = 400


def test_no_module_of_the_packages_is_over_400_lines() -> None:
    sizes = {
        str(path.relative_to(ROOT)): len(path.read_text(encoding="utf-8").splitlines())
        for package in ("shields", "safe_exo_env", "agents", "benchmarks")
        for path in (ROOT / package).rglob("*.py")
    }
    assert len(sizes) > 50  # the walk found the packages
    assert {name: n for name, n in sizes.items() if n > MAX_MODULE_LINES} == {}
