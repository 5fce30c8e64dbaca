"""LoRA through peft: :func:`attach_lora`, its target presets per backbone family, and its ``ADAPTERS`` record."""

from .lora import (LORA_TARGET_PRESETS, FamilyTargets, LoraAdapterConfig, attach_lora, install_lora, lora_targets,
                   register_lora_targets, resolve_lora_targets)
from .peft_io import merge_lora, save_peft_lora

__all__ = ["LORA_TARGET_PRESETS", "FamilyTargets", "LoraAdapterConfig", "attach_lora", "install_lora",
           "lora_targets", "merge_lora", "save_peft_lora", "register_lora_targets", "resolve_lora_targets"]
