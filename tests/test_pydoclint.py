"""The docstrings follow the project's Sphinx convention, checked by pydoclint with the options
of ``[tool.pydoclint]`` in ``pyproject.toml``.

What is checked, in every module of the packages and of ``benchmarks``: a documented function
lists each argument with one ``:param name:`` (no type: the signature has it), in signature
order, ``*args``/``**kwargs`` included (stars omitted); a class documents its ``__init__``
arguments in the class docstring; a function that raises has ``:raises E:``; a generator has
``:yield:``; private functions are exempt. Ruff's D101-D103 make every public class, method
and function have a docstring to check. Not checked (:data:`NOT_CHECKED`):
``:return:`` is optional, and ``:raises:`` may name what a function's callees raise on its
input.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("shields", "safe_exo_env", "agents", "benchmarks")
#: pydoclint's codes this project does not hold its docstrings to, and why.
NOT_CHECKED = {
    # a summary such as "The run's config as JSON data." names what is returned
    "DOC201": "no :return: section",
    # pydoclint sees only the raise statements in the body (it takes ``raise r.fail(...)`` for
    # an exception named ``r.fail``), while ``:raises:`` also names the errors a function's
    # callees raise on its input
    "DOC502": ":raises: without a raise statement in the body",
    "DOC503": ":raises: naming other exceptions than the body's raise statements",
}
PYDOCLINT = "import sys; from pydoclint.main import main; sys.exit(main())"
VIOLATION = re.compile(r"^(?P<where>\S+?:\d+): (?P<code>DOC\d+): (?P<message>.*)$")


def _violations(paths: list[Path]) -> list[str]:
    """pydoclint's violations in ``paths``, except :data:`NOT_CHECKED`, as ``file:line: code``."""
    command = [
        sys.executable,
        "-c",
        PYDOCLINT,
        f"--config={ROOT / 'pyproject.toml'}",
        "--quiet",
        "--show-filenames-in-every-violation-message=True",
        *map(str, paths),
    ]
    out = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    lines = (out.stdout + out.stderr).splitlines()
    found = [m for m in map(VIOLATION.match, (s.strip() for s in lines)) if m]
    if out.returncode != 0 and not found:  # pydoclint failed, not the docstrings
        raise AssertionError(out.stdout + out.stderr)
    return [
        f"{m['where']}: {m['code']}: {m['message']}" for m in found if m["code"] not in NOT_CHECKED
    ]


def test_every_docstring_of_the_packages_follows_the_convention() -> None:
    problems = _violations([ROOT / p for p in PACKAGES])
    assert not problems, "\n".join(problems)


def test_every_public_class_method_and_function_has_a_docstring_to_check() -> None:
    """pydoclint checks only the docstrings there are; ruff's D101-D103 find the missing ones."""
    command = [sys.executable, "-m", "ruff", "check", "--select", "D101,D102,D103", *PACKAGES]
    out = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_the_check_finds_what_the_convention_forbids(tmp_path: Path) -> None:
    module = tmp_path / "bad.py"
    module.write_text(
        '''
def missing(a: int, b: int) -> None:
    """Summary only."""


def unordered(a: int, b: int) -> None:
    """Summary.

    :param b: the b.
    :param a: the a.
    """


def raises(a: int) -> None:
    """Summary.

    :param a: the a.
    """
    if a:
        raise ValueError(a)


class Thing:
    """A class documents its __init__ arguments.

    :param other: not an argument.
    """

    def __init__(self, value: int) -> None:
        self.value = value


def returns(a: int) -> int:
    """Summary, naming the result.

    :param a: the a.
    """
    return a


def _private(a: int) -> None:
    """Private functions are exempt."""
''',
        encoding="utf-8",
    )
    found: dict[str, set[str]] = {}
    for line in _violations([module]):
        code, name = re.search(r"(DOC\d+): \w+ `([\w.]+)`", line).groups()
        found.setdefault(name, set()).add(code)
    assert found == {
        "missing": {"DOC101", "DOC103"},  # a and b undocumented
        "unordered": {"DOC104", "DOC105"},
        "raises": {"DOC501"},
        "Thing.__init__": {"DOC103"},  # documents "other", not "value"
    }  # ``returns`` passes (:return: is optional), and ``_private`` is not checked
