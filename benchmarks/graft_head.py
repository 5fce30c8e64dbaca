"""Give a pretrained DUSt3R pair model other heads: a weights file with WEIGHTS' encoder and decoders and the
freshly initialised heads of a recipe's backbone, so that a long run with a new head (a light DPT in place of the
linear one) starts from trained features, not from random weights.

    python benchmarks/graft_head.py backbones/dust3r/weights/dust3r_mini.safetensors \
        --recipe runs/screen_dpt/recipe.yaml --out runs/pretrain_data/dpt_from_stage6.safetensors

then train with ``backbone.pretrained=`` that file and the recipe's ``backbone.name`` and ``backbone.config``. Every
key of the new backbone outside its heads must be in WEIGHTS with the same shape, and WEIGHTS may hold nothing else
beside its own heads: the encoder and decoders carry over whole, and the result loads strictly.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Dict, Mapping

import torch
from safetensors.torch import save_file

import geoadapt
from geoadapt.files import atomic_target
from geoadapt.backbones.dust3r.loading import read_dust3r_checkpoint
from geoadapt.weights import CheckpointError, load_strict, unshared_tensors

HEADS = ("downstream_head1.", "downstream_head2.")


def graft_heads(body: Mapping[str, torch.Tensor], fresh: Mapping[str, torch.Tensor],
                source: str = "weights") -> Dict[str, torch.Tensor]:
    """``fresh``'s head tensors and ``body``'s others, for every key of ``fresh``.

    Raises:
        CheckpointError: naming the body keys ``body`` lacks, holds with another shape, or holds beyond ``fresh``.
    """
    is_head = lambda key: key.startswith(HEADS)  # noqa: E731
    missing = [key for key in fresh if not is_head(key) and key not in body]
    extra = [key for key in body if not is_head(key) and key not in fresh]
    reshaped = [f"{key}: {list(body[key].shape)} vs {list(fresh[key].shape)}" for key in fresh
                if not is_head(key) and key in body and body[key].shape != fresh[key].shape]
    for label, keys in (("lacks", missing), ("holds beyond the new backbone", extra), ("differs in shape", reshaped)):
        if keys:
            raise CheckpointError(f"{source} {label} {len(keys)} encoder / decoder key(s): {', '.join(keys[:5])}")
    return {key: fresh[key] if is_head(key) else body[key] for key in fresh}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("weights", type=Path, help="a DUSt3R-family checkpoint or weights file")
    parser.add_argument("--recipe", type=Path, required=True, help="a recipe whose backbone has the new heads")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=0, help="seeds the new heads' initialisation")
    args = parser.parse_args()
    spec = geoadapt.load_recipe(args.recipe).backbone
    body = read_dust3r_checkpoint(args.weights).state_dict  # tensors only: bare weights do not say their heads
    torch.manual_seed(args.seed)
    target = geoadapt.create_backbone(spec.name, **spec.config)
    state = graft_heads(body, target.state_dict(), source=str(args.weights))
    load_strict(target, state, source=str(args.out))
    with atomic_target(args.out) as temporary:
        save_file(unshared_tensors(state), str(temporary), metadata={"grafted_from": str(args.weights)})
    heads = sum(key.startswith(HEADS) for key in state)
    print(f"wrote {args.out}: {args.weights}'s encoder and decoders, {heads} new head tensors")


if __name__ == "__main__":
    main()
