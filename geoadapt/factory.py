"""``create_backbone`` and ``list_backbones``: the timm-style front door to the backbone registry."""

from __future__ import annotations

from typing import Any, List, Optional

from .backbone_base import GeometryBackbone
from .registry import BACKBONES

__all__ = ["create_backbone", "list_backbones"]


def create_backbone(name: str, pretrained: Optional[str] = None, **config: Any) -> GeometryBackbone:
    """Build a registered backbone.

    Args:
        name: a preset (``"dust3r_vitl_512_dpt"``, ``"vggt_1b"``, ...) or a family (``"dust3r"``, ``"vggt"``),
            whose architecture then comes from ``config`` or from the checkpoint itself.
        pretrained: a local checkpoint (file, Hugging Face style folder, or an ``org/name`` id already in the
            local Hugging Face cache), or ``"bundled"`` for a preset whose weights ship with geoadapt
            (``dust3r_mini``). Nothing is ever downloaded.
        **config: architecture arguments of the family (see each family's documentation).

    Returns:
        the backbone, in eval mode, with ``model.preset`` set to ``name``.
    """
    factory = BACKBONES.get(name)
    model = factory(pretrained=pretrained, **config)
    if not isinstance(model, GeometryBackbone):
        raise TypeError(f"backbone factory {name!r} returned {type(model).__name__}, not a GeometryBackbone")
    if model.preset is None:
        model.preset = name
    return model.eval()


def list_backbones(pattern: Optional[str] = None) -> List[str]:
    """Registered backbone names, optionally filtered by a shell-style pattern (``"dust3r_*"``)."""
    return BACKBONES.names(pattern)
