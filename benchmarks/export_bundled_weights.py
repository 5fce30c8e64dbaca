"""Export the backbone weights of a training checkpoint as the bundled ``dust3r_mini`` weights file.

    python benchmarks/export_bundled_weights.py runs/pretrain_mini/checkpoint.pt

writes ``backbones/dust3r/weights/dust3r_mini.safetensors`` (what ``pretrained="bundled"`` loads), checking first
that the weights load strictly into the preset. Works on a run still in progress (its latest atomic checkpoint).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from safetensors.torch import save_file

from geoadapt import create_backbone
from geoadapt.backbones.dust3r.presets import BUNDLED_WEIGHTS
from geoadapt.files import atomic_target
from geoadapt.train.checkpoint import load_checkpoint
from geoadapt.weights import load_strict, unshared_tensors

PRESET = "dust3r_mini"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path, help="checkpoint.pt of a pretrain_mini run")
    parser.add_argument("--out", type=Path, default=None, help="output file (default: the bundled weights path)")
    args = parser.parse_args()
    payload = load_checkpoint(args.checkpoint)
    state = {name: tensor.contiguous() for name, tensor in payload["model"].items()}
    load_strict(create_backbone(PRESET), state, source=str(args.checkpoint))
    out = args.out or Path(__file__).resolve().parents[1] / "backbones" / "dust3r" / BUNDLED_WEIGHTS[PRESET]
    with atomic_target(out) as temporary:  # a DPT head lists its refinement layers under two names
        save_file(unshared_tensors(state), str(temporary), metadata={
            "preset": PRESET, "recipe": "pretrain_mini", "step": str(payload.get("step")),
            "dtype": str(next(iter(state.values())).dtype)})
    size = out.stat().st_size / 2**20
    print(f"wrote {out} ({size:.1f} MiB) from step {payload.get('step')} of {args.checkpoint}")


if __name__ == "__main__":
    main()
