"""``benchmarks/gpu_memory.py``: the saved-tensor count behind the GPU memory estimate."""

import pytest
import torch
import torch.utils.checkpoint


@pytest.fixture(scope="module")
def gpu_memory(load_benchmark):
    return load_benchmark("gpu_memory")


def test_each_saved_storage_counts_once_and_parameters_not_at_all(gpu_memory):
    weight = torch.nn.Parameter(torch.randn(8, 8))
    count = gpu_memory.SavedTensorCount([weight])
    x = torch.randn(4, 8, requires_grad=True)
    with torch.autograd.graph.saved_tensors_hooks(count.pack, count.unpack):
        y = (x @ weight).relu()  # mm saves x and the weight; relu its output
        (y * y).sum()  # saves y twice: one storage
    assert count.total == x.nbytes + y.nbytes


def test_what_a_block_saves_is_attributed_to_it(gpu_memory):
    class Model(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.enc_blocks = torch.nn.ModuleList([torch.nn.Linear(8, 8), torch.nn.Linear(8, 8)])
            self.head = torch.nn.Linear(8, 8)

        def forward(self, x):
            return self.head(self.enc_blocks[1](self.enc_blocks[0](x)).relu())

    model = Model()
    count = gpu_memory.SavedTensorCount(list(model.parameters()))
    x = torch.randn(4, 8, requires_grad=True)
    with torch.autograd.graph.saved_tensors_hooks(count.pack, count.unpack), \
            count.attributing_blocks(model):
        model(x).sum()
    assert set(count.per_block) == {"enc_blocks.0", "enc_blocks.1"}
    assert count.per_block["enc_blocks.0"] == count.per_block["enc_blocks.1"] == x.nbytes  # each block's input
    assert count.total == 3 * x.nbytes  # and the relu's output, saved outside every block


def test_the_inputs_a_checkpointed_block_keeps_are_counted(gpu_memory):
    block = torch.nn.Sequential(torch.nn.Linear(8, 8), torch.nn.Tanh(), torch.nn.Linear(8, 8))
    model = torch.nn.Module()
    model.enc_blocks = torch.nn.ModuleList([block])
    count = gpu_memory.SavedTensorCount(list(model.parameters()))
    x = torch.randn(4, 8, requires_grad=True)
    with torch.autograd.graph.saved_tensors_hooks(count.pack, count.unpack), \
            count.attributing_blocks(model):
        torch.utils.checkpoint.checkpoint(model.enc_blocks[0], x, use_reentrant=False).sum()
    assert count.total == x.nbytes  # the block's input only: what is inside is recomputed in backward


def test_bf16_counted_with_float32_kernels_saves_what_bf16_autocast_saves(gpu_memory):
    from geoadapt import create_backbone

    model = create_backbone("dust3r_tiny_dpt").train()
    images = torch.rand(1, 2, 3, 112, 112)
    totals = []
    for context in (torch.autocast("cpu", dtype=torch.bfloat16), gpu_memory.precision_context("bf16")):
        count = gpu_memory.SavedTensorCount(list(model.parameters()))
        with torch.autograd.graph.saved_tensors_hooks(count.pack, count.unpack), context:
            model(images)
        totals.append(count.total)
    assert totals[0] == totals[1]
    assert totals[0] < _fp32_total(gpu_memory, model, images)  # bf16 saves less: the check can fail


def _fp32_total(gpu_memory, model, images) -> int:
    count = gpu_memory.SavedTensorCount(list(model.parameters()))
    with torch.autograd.graph.saved_tensors_hooks(count.pack, count.unpack):
        model(images)
    return count.total
