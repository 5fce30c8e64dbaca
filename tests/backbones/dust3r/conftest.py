"""One intra-op thread for these tests: tiny models gain nothing from more, and a shared machine loses a lot."""

import pytest
import torch


@pytest.fixture(autouse=True, scope="package")
def _one_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
