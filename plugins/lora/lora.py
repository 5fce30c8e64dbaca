"""LoRA on a geoadapt backbone, through peft (``LoraConfig`` + ``inject_adapter_in_model``).

Attach after the pretrained weights are loaded (``create_backbone(name, pretrained=...)`` then ``attach_lora``):
peft wraps each target ``nn.Linear`` and keeps its weight as ``<name>.base_layer.weight``, and LoRA's B matrix
starts at zero, so the outputs are the base model's until training moves it. (The official ColonAdapter code
wraps first and then loads the checkpoint with ``strict=False``, leaving every wrapped weight at random init.)
"""

from __future__ import annotations

import difflib
import logging
import numbers
import re
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

from torch import nn

from geoadapt.adapters import check_backbone, install_adapter, is_adapter_key, register_adapter
from geoadapt.backbone_base import GeometryBackbone
from geoadapt.checks import check_in_range
from geoadapt.model_state import model_state

from ..layer_selection import LayersSpec, layers_record, resolve_layers
from .peft_io import LORA_PREFIX, merge_lora, save_peft_lora

__all__ = ["LoraAdapterConfig", "FamilyTargets", "LORA_TARGET_PRESETS", "register_lora_targets",
           "resolve_lora_targets", "summarise_targets", "attach_lora", "install_lora", "lora_targets"]

logger = logging.getLogger(__name__)

ATTENTION = ("attn.qkv", "attn.proj", "cross_attn.projq", "cross_attn.projk", "cross_attn.projv", "cross_attn.proj")
MLP = ("mlp.fc1", "mlp.fc2")


@dataclass(frozen=True)
class FamilyTargets:
    """Where LoRA goes in one backbone family.

    Attributes:
        stacks: the block containers (``nn.ModuleList`` paths), e.g. ``("enc_blocks", "dec_blocks")``; ``layers=``
            counts blocks inside each of them.
        presets: preset name -> module paths inside a block (``"attn.qkv"``, ...). Paths a block lacks are skipped.
    """

    stacks: Tuple[str, ...]
    presets: Mapping[str, Tuple[str, ...]]

    def pattern(self, preset: str) -> str:
        stacks = "|".join(re.escape(s) for s in self.stacks)
        inner = "|".join(re.escape(p) for p in self.presets[preset])
        return rf"(?:{stacks})\.\d+\.(?:{inner})"

    def block_index(self, module_name: str) -> Optional[int]:
        """The block index of ``module_name`` inside one of the stacks, or None outside them."""
        for stack in self.stacks:
            match = re.match(rf"{re.escape(stack)}\.(\d+)(?:\.|$)", module_name)
            if match:
                return int(match.group(1))
        return None


# Every family offers these: "colonadapter" (the paper's choice), "attention" (the same: every attention linear
# of the block stacks) and "attention+mlp".
_STANDARD_PRESETS = {"colonadapter": ATTENTION, "attention": ATTENTION, "attention+mlp": ATTENTION + MLP}

LORA_TARGET_PRESETS: Dict[str, FamilyTargets] = {
    # ColonAdapter's set: attention of the encoder and of both decoders (self: qkv, proj; cross: q, k, v, proj),
    # not the MLPs, decoder_embed or the heads.
    "dust3r": FamilyTargets(stacks=("enc_blocks", "dec_blocks", "dec_blocks2"), presets=_STANDARD_PRESETS),
    # MASt3R is DUSt3R with another head: the same blocks.
    "mast3r": FamilyTargets(stacks=("enc_blocks", "dec_blocks", "dec_blocks2"), presets=_STANDARD_PRESETS),
    # The VGGT equivalent: attention of the DINOv2 patch encoder and of the frame / global aggregator blocks.
    "vggt": FamilyTargets(stacks=("aggregator.patch_embed.blocks", "aggregator.frame_blocks",
                                  "aggregator.global_blocks"), presets=_STANDARD_PRESETS),
    # π³: attention of the DINOv2 encoder and of the alternating decoder, not the point / conf / camera branches.
    "pi3": FamilyTargets(stacks=("encoder.blocks", "decoder"), presets=_STANDARD_PRESETS),
}


def register_lora_targets(family: str, targets: FamilyTargets, *, override: bool = False) -> None:
    """Declare LoRA target presets for a backbone ``family`` (a third-party backbone, say)."""
    if family in LORA_TARGET_PRESETS and not override:
        raise ValueError(f"LoRA target presets for family {family!r} exist already; pass override=True to replace")
    LORA_TARGET_PRESETS[family] = targets


@dataclass
class LoraAdapterConfig:
    """Configuration of :func:`attach_lora` (what an adapter file records)."""

    rank: int = 16
    """LoRA rank r."""
    alpha: float = 1.0
    """LoRA alpha; the update is scaled by alpha / rank (ColonAdapter: 1 / 16)."""
    dropout: float = 0.1
    """dropout on the LoRA branch's input (training only)."""
    targets: Union[str, List[str]] = "colonadapter"
    """a preset of the backbone family (``LORA_TARGET_PRESETS``), a regex matched against whole module names, or a
    list of module names (a module matches a name it equals or ends with after a dot, as in peft)."""
    layers: LayersSpec = None
    """None (every block), N (the first N blocks of each stack) or a list of block indices (see plugins/layer_selection.py);
    modules outside the block stacks are not affected."""

    def __post_init__(self) -> None:
        if isinstance(self.rank, bool) or not isinstance(self.rank, numbers.Integral) or self.rank < 1:
            raise ValueError(f"rank must be a positive int, got {self.rank!r}")
        check_in_range(self.alpha, "alpha", 0, None, low_inclusive=False)
        check_in_range(self.dropout, "dropout", 0, 1, high_inclusive=False)
        if isinstance(self.targets, str):
            if not self.targets:
                raise ValueError("targets must be a preset name, a regex or a list of module names; got ''")
        else:
            targets = list(self.targets)
            if not targets or not all(isinstance(t, str) and t for t in targets):
                raise ValueError(f"targets must be a preset name, a regex or a non-empty list of module names; "
                                 f"got {self.targets!r}")
            self.targets = targets
        self.layers = layers_record(self.layers)


def _candidate_modules(model: nn.Module) -> List[str]:
    """Module names LoRA may target: the backbone's own, never inside another adapter (the DRM)."""
    return [name for name, _ in model.named_modules() if name and not is_adapter_key(model, name)]


def resolve_lora_targets(model: GeometryBackbone, targets: Union[str, Sequence[str]] = "colonadapter",
                         layers: LayersSpec = None) -> List[str]:
    """The names of the modules ``attach_lora(model, targets=..., layers=...)`` would wrap, in model order.

    Raises:
        ValueError: the targets match no module, an invalid regex, or ``layers`` out of range.
    """
    family = LORA_TARGET_PRESETS.get(model.family)
    presets = sorted(family.presets) if family else []
    names = _candidate_modules(model)
    if isinstance(targets, str):
        if family is not None and targets in family.presets:
            pattern, described = family.pattern(targets), f"preset {targets!r} of family {model.family!r}"
        else:
            pattern, described = targets, f"regex {targets!r}"
        try:
            compiled = re.compile(pattern)
        except re.error as error:
            raise ValueError(f"targets {targets!r} is neither a LoRA preset of family {model.family!r} "
                             f"(presets: {', '.join(presets) or 'none'}) nor a valid regex: {error}") from None
        matched = [name for name in names if compiled.fullmatch(name)]
    else:
        described = f"module names {list(targets)}"
        matched = [name for name in names if any(name == t or name.endswith("." + t) for t in targets)]
    if layers is not None:
        if family is None:
            raise ValueError(f"layers={layers!r} needs the block stacks of family {model.family!r}, which has no "
                             "LoRA target presets (register_lora_targets); select the blocks with a regex instead")
        sizes = [len(model.get_submodule(stack)) for stack in family.stacks if _has_module(model, stack)]
        chosen = set(resolve_layers(layers, max(sizes, default=0), where=f"the deepest block stack of "
                                                                         f"{type(model).__name__}"))
        matched = [name for name in matched if family.block_index(name) in chosen | {None}]
    if not matched:
        close = difflib.get_close_matches(targets, presets, n=1) if isinstance(targets, str) else []
        hint = f"Did you mean {close[0]!r}? " if close else ""
        examples = [name for name, module in model.named_modules() if isinstance(module, nn.Linear)][:8]
        raise ValueError(f"LoRA targets ({described}) match no module of {type(model).__name__}. {hint}Presets "
                         f"for family {model.family!r}: {', '.join(presets) or 'none'}; linear modules are named like "
                         f"{', '.join(examples) or '(no nn.Linear at all)'}")
    return matched


def _has_module(model: nn.Module, path: str) -> bool:
    try:
        model.get_submodule(path)
    except AttributeError:
        return False
    return True


def install_lora(model: GeometryBackbone, config: LoraAdapterConfig) -> Dict[str, Any]:
    """The install hook of the ``lora`` record: wrap the targets as ``config`` says; returns the wrapped modules.

    Attach through :func:`attach_lora` or :func:`geoadapt.adapters.install_adapter`, which also record it.
    """
    targeted = resolve_lora_targets(model, config.targets, config.layers)
    # peft's import is slow (transformers & co.): only pay it when LoRA is used.
    from peft import LoraConfig, inject_adapter_in_model

    peft_config = LoraConfig(r=config.rank, lora_alpha=config.alpha, lora_dropout=config.dropout, bias="none",
                             target_modules="|".join(re.escape(name) for name in targeted))
    inject_adapter_in_model(peft_config, model)
    for name in targeted:  # peft builds its layers in training mode: give them the mode of the layer they wrap
        layer = model.get_submodule(name)
        layer.train(layer.get_base_layer().training)
    # peft froze everything but its own layers, an adapter attached earlier included: install_adapter resets that.
    logger.info("LoRA (rank %d, alpha %g) on %d modules of %s: %s", config.rank, config.alpha, len(targeted),
                type(model).__name__, summarise_targets(targeted, LORA_TARGET_PRESETS.get(model.family)))
    return {"targeted": list(targeted)}


def lora_targets(model: GeometryBackbone) -> Tuple[str, ...]:
    """The names of the modules LoRA wrapped in ``model`` (attached or merged), in model order."""
    state = model_state(model)
    attached = state.adapters.get("lora") or state.merged.get("lora")
    if attached is None:
        raise ValueError(f"no LoRA is attached to this {type(model).__name__} (geoadapt.attach_lora)")
    return tuple(attached.placement["targeted"])


def summarise_targets(names: Sequence[str], family: Optional[FamilyTargets]) -> str:
    """``enc_blocks.{0..23}.attn.qkv``-style summary of module names, for logs."""
    groups: Dict[str, List[int]] = {}
    for name in names:
        index = family.block_index(name) if family else None
        if index is None:
            groups.setdefault(name, [])
        else:
            groups.setdefault(re.sub(rf"\.{index}(\.|$)", r".{}\1", name, count=1), []).append(index)
    return ", ".join(key.replace("{}", _index_runs(blocks)) if blocks else key for key, blocks in groups.items())


def _index_runs(indices: Sequence[int]) -> str:
    """``[0, 1, 2, 5] -> "{0-2,5}"``."""
    runs: List[List[int]] = []
    for index in sorted(indices):
        if runs and index == runs[-1][1] + 1:
            runs[-1][1] = index
        else:
            runs.append([index, index])
    return "{" + ",".join(str(a) if a == b else f"{a}-{b}" for a, b in runs) + "}"


def attach_lora(model: GeometryBackbone, rank: int = 16, alpha: float = 1.0, dropout: float = 0.1,
                targets: Union[str, Sequence[str]] = "colonadapter", layers: LayersSpec = None,
                config: Optional[LoraAdapterConfig] = None) -> GeometryBackbone:
    """Add LoRA to the linear layers of ``model`` in place (peft), freeze everything but the adapters, return it.

    Args:
        model: a backbone with its pretrained weights loaded already.
        rank, alpha, dropout: LoRA's r, alpha (scaling alpha / r) and branch dropout. ColonAdapter: 16, 1.0, 0.1.
        targets: ``"colonadapter"`` (DUSt3R: encoder ``attn.qkv`` / ``attn.proj``, both decoders' self-attention
            ``qkv`` / ``proj`` and cross-attention ``projq`` / ``projk`` / ``projv`` / ``proj``; VGGT: the attention
            of the patch encoder and the aggregator; MASt3R: as DUSt3R; π³: the attention of the DINOv2 encoder and
            of the frame / global decoder), ``"attention"`` (the same), ``"attention+mlp"``, a regex over whole
            module names, or a list of module names.
        layers: None (all blocks), N (the first N blocks of every block stack) or a list of block indices.
        config: a :class:`LoraAdapterConfig` holding all of the above instead (the other arguments must then be
            left at their defaults).

    Returns:
        ``model``; :func:`lora_targets` names the wrapped modules (also logged at INFO).

    Raises:
        ValueError: LoRA is attached already, the targets match nothing, or an argument is out of range.
    """
    check_backbone(model, "attach_lora")
    arguments = LoraAdapterConfig(rank, alpha, dropout, targets, layers)
    if config is not None:
        if arguments != LoraAdapterConfig():
            raise ValueError("attach_lora: pass either config=LoraAdapterConfig(...) or the keyword arguments "
                             f"rank/alpha/dropout/targets/layers, not both (got config={config} and {arguments})")
        if not isinstance(config, LoraAdapterConfig):
            raise TypeError(f"config must be a LoraAdapterConfig, got {type(config).__name__}")
        arguments = config
    return install_adapter(model, "lora", arguments)


register_adapter("lora", config_class=LoraAdapterConfig, install=install_lora, attach=attach_lora,
                 key_prefix=LORA_PREFIX, merge=merge_lora, save_peft=save_peft_lora)
