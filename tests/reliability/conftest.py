"""Fixtures of the fault tests: the trainer tests' stand-in components and toy recipe, shared from tests/train."""

import importlib.util
import sys
from pathlib import Path

_TRAIN_CONFTEST = Path(__file__).parents[1] / "train" / "conftest.py"


def _train_fixtures():
    name = "geoadapt_test_train_fixtures"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, _TRAIN_CONFTEST)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


_fixtures = _train_fixtures()
standins = _fixtures.standins
write_recipe = _fixtures.write_recipe
read_train_log = _fixtures.read_train_log
