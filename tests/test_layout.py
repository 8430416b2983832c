"""The code's shape (issue 14): every import names something that exists, modules stay small.

Static checks on the source tree (no JAX): they catch a module moved without its function-level
importers (``from artmuscle import chain`` inside a function fails only when that path runs),
and files or functions that grew past the sizes STYLE.md asks for.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "artmuscle"
MAX_FILE_LINES = 550
MAX_BODY_LINES = 80
#: Files allowed past the limit, with the reason.
LONG_FILES = {
    "ocp/ilqr.py": "the box-DDP solver: backward pass, box-QP, line search and the jit'd driver "
                   "share private state; splitting it scatters one algorithm",
}
#: Functions allowed past the limit (body lines, signature and docstring excluded), with why.
LONG_FUNCTIONS: dict[str, str] = {}


def _sources() -> list[Path]:
    return sorted(SRC.rglob("*.py"))


def _imports(tree: ast.AST) -> list[tuple[str, str, int]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.split(".")[0] == "artmuscle":
            out += [(node.module, a.name, node.lineno) for a in node.names]
    return out


def test_every_artmuscle_import_resolves():
    bad = []
    for path in _sources():
        for module, name, line in _imports(ast.parse(path.read_text())):
            rel = f"{path.relative_to(SRC.parent)}:{line}"
            if importlib.util.find_spec(module) is None:
                bad.append(f"{rel}: no module {module}")
                continue
            mod = importlib.import_module(module)
            if not hasattr(mod, name) and not (
                    hasattr(mod, "__path__") and importlib.util.find_spec(f"{module}.{name}")):
                bad.append(f"{rel}: {module} has no {name}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(SRC)))
def test_module_and_function_sizes(path: Path):
    rel = str(path.relative_to(SRC))
    text = path.read_text()
    n_lines = text.count("\n")
    if rel not in LONG_FILES:
        assert n_lines <= MAX_FILE_LINES, f"{rel}: {n_lines} lines (limit {MAX_FILE_LINES})"
    for node in ast.walk(ast.parse(text)):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]  # the docstring
        if not body:
            continue
        length = body[-1].end_lineno - body[0].lineno + 1
        key = f"{rel}::{node.name}"
        if key not in LONG_FUNCTIONS:
            assert length <= MAX_BODY_LINES, f"{key}: body of {length} lines"
