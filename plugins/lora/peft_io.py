"""LoRA's hooks that go through peft: merging into the base weights and writing peft's own folder layout."""

from __future__ import annotations

import logging
from pathlib import Path

from geoadapt.backbone_base import GeometryBackbone
from geoadapt.files import atomic_target

__all__ = ["merge_lora", "save_peft_lora", "LORA_PREFIX"]

logger = logging.getLogger(__name__)

LORA_PREFIX = "lora_"
"""peft's prefix of LoRA's parameter names (``lora_A``, ``lora_B``): it alone decides which tensors are LoRA's."""


def merge_lora(model: GeometryBackbone) -> None:
    """Fold LoRA into the wrapped layers (peft's merge) and put the plain ``nn.Linear`` layers back, in place."""
    from peft.tuners.tuners_utils import BaseTunerLayer

    wrapped = [name for name, module in model.named_modules() if isinstance(module, BaseTunerLayer)]
    for name in wrapped:
        layer = model.get_submodule(name)
        layer.merge()
        parent_name, _, child_name = name.rpartition(".")
        setattr(model.get_submodule(parent_name), child_name, layer.get_base_layer())
    del model.peft_config
    logger.info("merged LoRA into %d layers", len(wrapped))


def save_peft_lora(model: GeometryBackbone, folder: Path) -> None:
    """LoRA in peft's own layout: its config (``LoraConfig.save_pretrained``) and the tensors under the names
    ``get_peft_model_state_dict`` gives a ``PeftModel`` (``base_model.model.<module>.lora_A.weight``)."""
    from safetensors.torch import save_file

    config = model.peft_config["default"]
    config.base_model_name_or_path = model.preset
    config.save_pretrained(str(folder))
    tensors = {f"base_model.model.{key.replace('.default.', '.')}": value.detach().cpu().contiguous()
               for key, value in model.state_dict().items() if any(part.startswith(LORA_PREFIX)
                                                                   for part in key.split("."))}
    with atomic_target(folder / "adapter_model.safetensors") as temporary:
        save_file(tensors, str(temporary), metadata={"format": "pt"})
    logger.info("saved LoRA for peft (%d tensors) to %s", len(tensors), folder)
