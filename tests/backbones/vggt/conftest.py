"""VGGT tests run single-threaded: the tiny models are latency-bound, and on a shared 2-core machine intra-op
threads mostly wait on each other (measured: 0.6 s with 1 thread vs 15 s with 2 for the golden forward)."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
