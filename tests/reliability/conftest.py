"""Fixtures of the fault tests: the trainer tests' stand-in components and toy recipe, shared from tests/train."""

from pathlib import Path

from module_files import load_module_once

_fixtures = load_module_once("geoadapt_test_train_fixtures", Path(__file__).parents[1] / "train" / "conftest.py")
standins = _fixtures.standins
write_recipe = _fixtures.write_recipe
read_train_log = _fixtures.read_train_log
