"""Benchmark scripts are not part of the package: tests import them by name (benchmarks/ is on pytest's path)."""

import importlib

import pytest


@pytest.fixture(scope="package")
def load_benchmark():
    """``load_benchmark(name)``: the module ``benchmarks/<name>.py``."""
    return importlib.import_module
