"""No function in geoadapt/, plugins/ or backbones/ is longer than 60 lines of code, so each one fits on a screen."""

import ast
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
CHECKED_FOLDERS = ("geoadapt", "plugins", "backbones")
MAX_CODE_LINES = 60


def _body_start(node: ast.AST) -> int:
    """The first line of a function after its docstring."""
    first = node.body[0]
    has_docstring = (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                     and isinstance(first.value.value, str))
    return first.end_lineno + 1 if has_docstring else first.lineno


def code_lines(node: ast.AST, lines: list) -> int:
    """Lines of a function that hold code: its docstring, comments and blank lines not counted."""
    body = lines[_body_start(node) - 1:node.end_lineno]
    return sum(1 for line in body if line.strip() and not line.strip().startswith("#"))


def long_functions(path: Path) -> dict:
    """``{"relative/path.py::name": code lines}`` of the functions in ``path`` longer than the limit."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    found = {}
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and code_lines(node, lines) > MAX_CODE_LINES:
            found[f"{path.relative_to(REPO_ROOT).as_posix()}::{node.name}"] = code_lines(node, lines)
    return found


def test_no_function_is_longer_than_the_limit():
    found = {}
    for folder in CHECKED_FOLDERS:
        for path in sorted((REPO_ROOT / folder).rglob("*.py")):
            found.update(long_functions(path))
    assert not found, f"functions over {MAX_CODE_LINES} lines of code (split them): {found}"


def test_the_counter_skips_docstrings_comments_and_blank_lines():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_CODE_LINES))
    source = f'def f():\n    """Doc.\n\n    More doc.\n    """\n    # a comment\n\n{body}\n'
    node = ast.parse(source).body[0]
    assert code_lines(node, source.splitlines()) == MAX_CODE_LINES
    longer = source + "    return x0\n"
    assert code_lines(ast.parse(longer).body[0], longer.splitlines()) == MAX_CODE_LINES + 1
