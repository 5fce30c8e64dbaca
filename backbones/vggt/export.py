"""Writing an (adapted, merged) VGGT as the official checkpoint: a state dict under the official key names."""

from __future__ import annotations

from pathlib import Path
from typing import Dict

import torch

from geoadapt.files import atomic_target
from geoadapt.registry import EXPORTERS

__all__ = ["write_official_state_dict"]


@EXPORTERS.register("vggt")
def write_official_state_dict(model, state_dict: Dict[str, torch.Tensor], path: Path) -> None:
    """The state dict, as ``facebook/VGGT-1B``'s ``model.pt`` holds it (``VGGT().load_state_dict`` reads it);
    a ``.safetensors`` path gets the same tensors as safetensors (its ``model.safetensors``)."""
    with atomic_target(path) as temporary:
        if path.suffix == ".safetensors":
            from safetensors.torch import save_file

            save_file({k: v.contiguous() for k, v in state_dict.items()}, str(temporary))
        else:
            torch.save(state_dict, temporary)


write_official_state_dict.family = "vggt"
