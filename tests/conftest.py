"""Shared test fixtures. Kept inside tests/ so the source tree never shadows the installed package."""

from pathlib import Path

import pytest
import torch

REPO_ROOT = Path(__file__).resolve().parents[1]
REFERENCE_DIR = REPO_ROOT / "tests" / "reference"


@pytest.fixture(autouse=True)
def _seed_everything():
    torch.manual_seed(0)


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    """Two threads on a shared 2-core machine spin against each other: small models run about 10x faster on one."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """``tests/reference``: data made with the official implementations, one folder per family (see its READMEs)."""
    return REFERENCE_DIR
