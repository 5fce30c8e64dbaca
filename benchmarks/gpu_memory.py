"""GPU memory of the reference recipe at full size, estimated from exact counts on the CPU: which GPU a user needs.

The model is ``colonadapter.yaml``'s: an official-format ViT-L 512_dpt checkpoint (procedural weights, as
``full_size_run.py``), LoRA rank 16 and the DRM, the ColonAdapter objective with its flow, appearance and pose nets,
frames t-1, t, t+1 at 224 x 224. One training step holds on a GPU

    weights (every parameter, fp32) + gradients and Adam moments of the trainable ones (fp32)
    + the activations autograd keeps for backward + what backward recomputes at once (checkpointing only).

The activations are counted, not guessed: every tensor saved for backward during one forward of the objective
(``torch.autograd.graph.saved_tensors_hooks``; each storage once, parameters left out), in fp32 and under bf16
autocast (with :class:`Float32Kernels`: the same tensors are saved), with ``backbone.gradient_checkpointing`` off
and on, at batch 1. Every saved tensor of this step belongs to one sample (the losses only reduce over the batch at
the end), so batch B holds B times as much. With checkpointing, the blocks' inputs are kept (counted as they enter)
and backward recomputes one block at a time: the largest block's own activations (counted in the pass without it)
are added. Not counted: the CUDA context and allocator slack (add about 1 GiB), and the transient buffers of single
kernels::

    python benchmarks/gpu_memory.py --work /tmp/gpu_memory
"""

from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path
from typing import Dict, Iterator, List, Optional

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_map

from docs_block import add_write_docs_argument, written_to_docs
from full_size_run import write_colon_frames, write_official_checkpoint

GIB = 2.0 ** 30

class SavedTensorCount:
    """Bytes of the distinct storages autograd saves for backward, in total and per running block.

    :meth:`pack` keeps each storage alive (as training would until backward) but hands autograd nothing back, so no
    backward can run and no tensor holds its own graph: returning the tensor itself would make a reference cycle
    for every saved output, and the memory of each counted forward would stay until the garbage collector runs.
    """

    def __init__(self, parameters: List[torch.Tensor]) -> None:
        self.parameter_storages = {p.untyped_storage().data_ptr() for p in parameters}
        self.storages: Dict[int, torch.UntypedStorage] = {}
        self.total = 0
        self.per_block: Dict[str, int] = {}
        self.block: Optional[str] = None

    def pack(self, tensor: torch.Tensor) -> None:
        storage = tensor.untyped_storage()
        key = storage.data_ptr()
        if key not in self.storages and key not in self.parameter_storages and storage.nbytes():
            self.storages[key] = storage
            self.total += storage.nbytes()
            if self.block is not None:
                self.per_block[self.block] = self.per_block.get(self.block, 0) + storage.nbytes()

    @staticmethod
    def unpack(_packed: None) -> torch.Tensor:
        raise RuntimeError("SavedTensorCount only counts: the forward it watched cannot be backpropagated")

    def _enter_block(self, name: str, inputs: tuple) -> None:
        """Count a block's tensor inputs too: gradient checkpointing keeps them itself, past the hooks."""
        self.block = name
        for value in inputs:
            if isinstance(value, torch.Tensor) and value.requires_grad:
                self.pack(value)

    @contextlib.contextmanager
    def attributing_blocks(self, model: torch.nn.Module) -> Iterator[None]:
        """Attribute what is saved inside each encoder and decoder block to that block."""
        handles = []
        for name, module in model.named_modules():
            parts = name.split(".")
            if len(parts) > 1 and parts[-1].isdigit() and parts[-2] in ("enc_blocks", "dec_blocks", "dec_blocks2"):
                handles.append(module.register_forward_pre_hook(
                    lambda _module, inputs, name=name: self._enter_block(name, inputs)))
                handles.append(module.register_forward_hook(lambda *_: setattr(self, "block", None)))
        try:
            yield
        finally:
            for handle in handles:
                handle.remove()


class Float32Kernels(TorchDispatchMode):
    """Matrix products, convolutions and attention on bf16 inputs computed in fp32, their results rounded to bf16.

    Autograd works above this mode, so it saves exactly the tensors (and dtypes) that bf16 autocast saves; only the
    kernels differ. On CPUs without bf16 instructions (AVX2 only) those kernels are many times slower than fp32 ones.
    """

    SLOW = {torch.ops.aten.mm, torch.ops.aten.addmm, torch.ops.aten.bmm, torch.ops.aten.baddbmm,
            torch.ops.aten.convolution, torch.ops.aten._scaled_dot_product_flash_attention_for_cpu}

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func.overloadpacket not in self.SLOW or not any(
                isinstance(arg, torch.Tensor) and arg.dtype == torch.bfloat16 for arg in args):
            return func(*args, **kwargs)
        out = func(*tree_map(_to_float32, args), **kwargs)
        if isinstance(out, tuple):  # attention: (output, logsumexp); the log-sum-exp stays fp32 as in bf16
            return (out[0].to(torch.bfloat16),) + tuple(out[1:])
        return out.to(torch.bfloat16)


def _to_float32(value):
    return value.float() if isinstance(value, torch.Tensor) and value.dtype == torch.bfloat16 else value


def precision_context(precision: str) -> contextlib.ExitStack:
    """fp32: nothing; bf16: CPU autocast to bf16 with :class:`Float32Kernels` under it."""
    stack = contextlib.ExitStack()
    if precision == "bf16":
        stack.enter_context(torch.autocast("cpu", dtype=torch.bfloat16))
        stack.enter_context(Float32Kernels())
    return stack


def build(work: Path):
    """The recipe's model and objective (training mode), and its data set."""
    from geoadapt.recipe import load_recipe
    from geoadapt.recipe.build import build_dataset, build_model, build_objective

    checkpoint = work / "DUSt3R_ViTLarge_BaseDecoder_512_dpt.pth"
    if not checkpoint.is_file():
        write_official_checkpoint(checkpoint)
    data = work / "SimCol3D"
    if not data.is_dir():
        write_colon_frames(data, 6, 224)
    recipe = load_recipe("colonadapter", [f"backbone.pretrained={checkpoint}", f"data.root={data}"])
    return build_model(recipe).train(), build_objective(recipe).train(), build_dataset(recipe)


def saved_bytes(model, objective, dataset, precision: str) -> SavedTensorCount:
    """Count what one forward of the objective's main phase saves for backward, on one sample."""
    samples = torch.utils.data.default_collate([dataset[0]])
    count = SavedTensorCount(list(model.parameters()) + list(objective.parameters()))
    with torch.autograd.graph.saved_tensors_hooks(count.pack, count.unpack), count.attributing_blocks(model), \
            precision_context(precision):
        objective(samples, model, "main")
    return count


def estimate(work: Path, batch: int = 8, precisions=("fp32", "bf16")) -> Dict[str, object]:
    """Activations measured on one sample, and the step's memory at ``batch``, per setting."""
    model, objective, dataset = build(work)
    parameters = list(model.parameters()) + list(objective.parameters())
    trainable = sum(p.numel() for p in parameters if p.requires_grad)
    fixed = {"weights_gib": sum(p.numel() for p in parameters) * 4 / GIB, "trainable_params": trainable,
             "grads_adam_gib": trainable * 4 * 3 / GIB}
    rows = {}
    for precision in precisions:
        largest_block = 0.0
        for checkpointing in (False, True):
            model.set_gradient_checkpointing(checkpointing)
            count = saved_bytes(model, objective, dataset, precision)
            if not checkpointing:
                largest_block = max(count.per_block.values()) / GIB
            recompute = largest_block * batch if checkpointing else 0.0
            rows[f"{precision}, checkpointing {'on' if checkpointing else 'off'}"] = row = {
                "activations_per_sample_gib": count.total / GIB, "recompute_gib": recompute,
                "total_gib": fixed["weights_gib"] + fixed["grads_adam_gib"] + batch * count.total / GIB + recompute}
            print(json.dumps({precision: row, "checkpointing": checkpointing}), flush=True)
    return {"batch": batch, **fixed, "settings": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="folder for the checkpoint and the frames")
    parser.add_argument("--batch", type=int, default=8, help="the batch to estimate for (the recipe's: 8)")
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    add_write_docs_argument(parser, "gpu_memory")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    result = estimate(args.work, args.batch, args.precisions)
    with written_to_docs(args.write_docs):
        print(f"| setting | activations per sample (GiB) | recompute at batch {result['batch']} (GiB) | "
              f"step total at batch {result['batch']} (GiB) |")
        print("|---|---|---|---|")
        for name, row in result["settings"].items():
            print(f"| {name} | {row['activations_per_sample_gib']:.2f} | {row['recompute_gib']:.2f} | "
                  f"{row['total_gib']:.1f} |")
        print(f"\nWeights {result['weights_gib']:.2f} GiB (fp32); {result['trainable_params']:,} trainable "
              f"parameters, {result['grads_adam_gib']:.2f} GiB of gradients and Adam moments.")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
