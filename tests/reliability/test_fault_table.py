"""docs/reference/faults.md and tests/reliability/ list the same cases: every row names a test that exists here,
and every test here has a row."""

import ast
import re
from pathlib import Path

HERE = Path(__file__).parent
TABLE = HERE.parents[1] / "docs" / "reference" / "faults.md"
ROW_TEST = re.compile(r"^\|.*\| `(test_\w+\.py)::(test_\w+)` \|$")


def _tests_here():
    found = set()
    for path in HERE.glob("test_*.py"):
        if path.name == Path(__file__).name:
            continue
        tree = ast.parse(path.read_text())
        found |= {(path.name, node.name) for node in tree.body
                  if isinstance(node, ast.FunctionDef) and node.name.startswith("test_")}
    return found


def _table_rows():
    return [ROW_TEST.match(line).groups() for line in TABLE.read_text().splitlines() if ROW_TEST.match(line)]


def test_every_row_names_a_test_and_every_test_has_a_row():
    rows = _table_rows()
    assert len(rows) == len(set(rows)), "a test is named by two rows"
    tests = _tests_here()
    assert sorted(set(rows) - tests) == [], "rows naming no test in tests/reliability"
    assert sorted(tests - set(rows)) == [], "tests without a row in docs/reference/faults.md"


def test_every_table_line_is_a_case_with_a_test():
    lines = [line for line in TABLE.read_text().splitlines()
             if line.startswith("|") and not line.startswith(("| Fault", "|---"))]
    assert lines and all(ROW_TEST.match(line) for line in lines)
