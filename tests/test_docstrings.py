"""Every public function documents each argument with one ``:param name:``, in signature order.

The Stable-Baselines3 habit (``stable_baselines3/ppo/ppo.py``): a reader of the docstring sees
every argument, in the order of the call. A class documents its ``__init__`` arguments in the
class docstring. The Gymnasium API methods (``reset``, ``step``, ``render``, ``close``) follow
Gymnasium's own documentation and are exempt, as are private names and dunders.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("shields", "safe_exo_env", "agents")
GYM_API = {"reset", "step", "render", "close"}


def _params(fn: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> list[str]:
    args = fn.args
    names = [a.arg for a in (*args.posonlyargs, *args.args, *args.kwonlyargs)]
    if args.vararg:
        names.insert(len(args.posonlyargs) + len(args.args), args.vararg.arg)
    if args.kwarg:
        names.append(args.kwarg.arg)
    if method and names and names[0] in ("self", "cls"):
        names = names[1:]
    return names


def _documented(doc: str | None) -> list[str]:
    return re.findall(r":param\s+(\*{0,2}\w+)\s*:", doc or "")


def _problems(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: list[str] = []

    def check(fn: ast.FunctionDef | ast.AsyncFunctionDef, doc: str | None, where: str) -> None:
        want = _params(fn, method="." in where or "class docstring" in where)
        got = [g.lstrip("*") for g in _documented(doc)]
        if want and got != want:
            out.append(
                f"{path.relative_to(ROOT)}:{fn.lineno} {where}: documents {got}, "
                f"signature has {want}"
            )

    for node in tree.body:
        public = not getattr(node, "name", "_").startswith("_")
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and public:
            check(node, ast.get_docstring(node), node.name)
        if isinstance(node, ast.ClassDef) and public:
            for item in node.body:
                if not isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                if item.name == "__init__":
                    check(item, ast.get_docstring(node), f"{node.name} (class docstring)")
                elif not item.name.startswith("_") and item.name not in GYM_API:
                    is_property = any(
                        (isinstance(d, ast.Name) and d.id in ("property", "cached_property"))
                        or (isinstance(d, ast.Attribute) and d.attr == "setter")
                        for d in item.decorator_list
                    )
                    if not is_property:
                        check(item, ast.get_docstring(item), f"{node.name}.{item.name}")
    return out


MODULES = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_public_functions_document_every_argument_in_order(path: Path) -> None:
    problems = _problems(path)
    assert not problems, "\n".join(problems)
