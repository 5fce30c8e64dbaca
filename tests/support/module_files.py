"""A test helper file (stand-ins, a toy data set, a docs example, a benchmark script) loaded as a module once per
process: executing such a file twice would register its names twice."""

import importlib.util
import sys
from pathlib import Path
from types import ModuleType


def load_module_once(name: str, path: Path) -> ModuleType:
    """The module ``name`` executed from ``path``, or the one already loaded under that name."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]
