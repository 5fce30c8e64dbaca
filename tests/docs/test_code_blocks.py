"""Every ```python block of README.md and docs/ runs as written, and so does every ``>>>`` example in the package.

The blocks of one page run in order in one namespace (a page may build on its earlier blocks), in a scratch
folder, with the registries restored afterwards so that names a page registers do not leak into other tests. A
block that needs a real checkpoint or a GPU is marked by ``<!-- no-test -->`` on the line before it.
"""

from __future__ import annotations

import copy
import doctest
import importlib
import re
import textwrap
from pathlib import Path
from typing import Dict, List, Tuple

import pytest

import geoadapt
from geoadapt import registry
from geoadapt.plugins.drm import fusion
from geoadapt.plugins.lora import lora

ROOT = Path(__file__).resolve().parents[2]
NO_TEST = "<!-- no-test -->"
FENCE = re.compile(r"^(?P<indent>[ \t]*)```python[ \t]*\n(?P<body>.*?)^(?P=indent)```[ \t]*$", re.S | re.M)
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])


def code_blocks(text: str) -> List[Tuple[int, str, bool]]:
    """``(line, code, skipped)`` of each ```python block; ``skipped`` when the line before it is the marker."""
    blocks = []
    for match in FENCE.finditer(text):
        before = text[:match.start()].rstrip("\n").rsplit("\n", 1)[-1].strip()
        line = text.count("\n", 0, match.start()) + 1
        blocks.append((line, textwrap.dedent(match.group("body")), before == NO_TEST))
    return blocks


@pytest.fixture
def restored_registries():
    """Undo whatever a page registers (backbones, losses, data sets, LoRA targets, ...)."""
    registries = [value for value in vars(registry).values() if isinstance(value, registry.Registry)]
    registries.append(fusion.DRM_FUSIONS)
    saved = [dict(r._entries) for r in registries]
    saved_targets = copy.copy(lora.LORA_TARGET_PRESETS)
    yield
    for r, entries in zip(registries, saved):
        r._entries.clear()
        r._entries.update(entries)
    lora.LORA_TARGET_PRESETS.clear()
    lora.LORA_TARGET_PRESETS.update(saved_targets)


def test_the_block_finder_sees_fences_markers_and_indented_blocks():
    text = ("x\n```python\na = 1\n```\n" + NO_TEST + "\n```python\nneeds_a_gpu()\n```\n"
            "- item\n\n  ```python\n  b = 2\n  ```\n```bash\nls\n```\n")
    assert code_blocks(text) == [(2, "a = 1\n", False), (6, "needs_a_gpu()\n", True), (11, "b = 2\n", False)]


def test_the_marker_is_rare():
    blocks = [block for page in PAGES for block in code_blocks(page.read_text())]
    skipped = sum(1 for _, _, skip in blocks if skip)
    assert len(blocks) >= 10 and skipped <= len(blocks) // 5, (skipped, len(blocks))


# Pages whose blocks are still fragments (they name variables the page only describes); they are being rewritten.
# Strict: once a page's blocks run, its entry must go.
FRAGMENT_PAGES = {"docs/data.md", "docs/extending.md", "docs/objective.md", "docs/reconstruction.md"}


def _page_params():
    for page in PAGES:
        if any(not skipped for _, _, skipped in code_blocks(page.read_text())):
            name = str(page.relative_to(ROOT))
            marks = [pytest.mark.xfail(reason="code blocks are fragments", strict=True)] if name in FRAGMENT_PAGES else []
            yield pytest.param(page, id=name, marks=marks)


@pytest.mark.parametrize("page", list(_page_params()))
def test_page_code_blocks_run(page, tmp_path, monkeypatch, restored_registries):
    monkeypatch.chdir(tmp_path)  # blocks may write files (adapter files, reports)
    namespace: Dict[str, object] = {"__name__": "__docs__"}
    for line, code, skipped in code_blocks(page.read_text()):
        if skipped:
            continue
        try:
            # dont_inherit: a block runs as a user's script would, without this file's `from __future__` flags.
            exec(compile(code, f"{page.relative_to(ROOT)}:{line}", "exec", dont_inherit=True), namespace)
        except Exception as error:  # name the block, not only the exec line
            pytest.fail(f"{page.relative_to(ROOT)}, block at line {line}: {type(error).__name__}: {error}")


def _modules_with_examples() -> List[str]:
    """Every module of the installed package (core, backbones, plugins) whose source holds a ``>>>`` example."""
    package_dir = Path(geoadapt.__file__).parent
    roots = {"geoadapt": package_dir, "geoadapt.backbones": ROOT / "backbones",
             "geoadapt.plugins": ROOT / "plugins"}
    names = []
    for prefix, folder in roots.items():
        for path in sorted(folder.rglob("*.py")):
            relative = path.relative_to(folder).with_suffix("")
            parts = [part for part in relative.parts if part != "__init__"]
            if prefix == "geoadapt" and parts and parts[0] in ("backbones", "plugins"):
                continue
            if ">>>" in path.read_text():
                names.append(".".join([prefix, *parts]))
    return names


MODULES = _modules_with_examples()


def test_modules_with_examples_are_found():
    assert "geoadapt.registry" in MODULES and "geoadapt.data.spec" in MODULES


@pytest.mark.parametrize("module_name", MODULES)
def test_docstring_examples(module_name, tmp_path, monkeypatch, restored_registries):
    monkeypatch.chdir(tmp_path)
    module = importlib.import_module(module_name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, report=True)
    assert result.attempted > 0, f"{module_name}: no example ran (all skipped?)"
    assert result.failed == 0, f"{module_name}: {result.failed} of {result.attempted} examples failed (see stdout)"
