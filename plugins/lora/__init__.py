"""LoRA through peft: :func:`attach_lora` and its target presets per backbone family."""

from .lora import (LORA_TARGET_PRESETS, FamilyTargets, LoraAdapterConfig, attach_lora, install_lora,
                   register_lora_targets, resolve_lora_targets)

__all__ = ["LORA_TARGET_PRESETS", "FamilyTargets", "LoraAdapterConfig", "attach_lora", "install_lora",
           "register_lora_targets", "resolve_lora_targets"]
