"""Registered MASt3R backbones: the family ``mast3r``, the released checkpoint's preset and a tiny test model.

``create_backbone("mast3r", pretrained=PTH)`` builds what the ``.pth``'s ``args.model = "AsymmetricMASt3R(...)"``
(or a folder's ``config.json``) describes, read without running pickle code and parsed without ``eval``, and
loads the weights strictly; ``create_backbone("mast3r_vitl_512_catmlpdpt_metric", pretrained=PTH)`` also checks
that the file is that model. The loading rules (aliases, missing ``dec_blocks2``) are DUSt3R's.
"""

from __future__ import annotations

from typing import Any, Dict, Optional

from geoadapt.registry import BACKBONES

from ..dust3r.presets import build_family, make_preset
from .config import Mast3rConfig
from .model import Mast3rBackbone

__all__ = ["PRESETS"]

_DESCRIPTORS = dict(output_mode="pts3d+desc24", two_confs=True, desc_conf_mode=("exp", 0, float("inf")))

PRESETS: Dict[str, Mast3rConfig] = {
    # MASt3R_ViTLarge_BaseDecoder_512_catmlpdpt_metric.pth (688.6 M parameters).
    "mast3r_vitl_512_catmlpdpt_metric": Mast3rConfig(
        img_size=(512, 512), patch_embed_cls="ManyAR_PatchEmbed", enc_embed_dim=1024, enc_depth=24,
        enc_num_heads=16, dec_embed_dim=768, dec_depth=12, dec_num_heads=12, **_DESCRIPTORS),
    # The golden case's architecture (48.4 M parameters, nearly all in the two full-width DPT heads).
    "mast3r_tiny": Mast3rConfig(img_size=(512, 512), enc_embed_dim=96, enc_depth=2, enc_num_heads=4,
                                dec_embed_dim=64, dec_depth=10, dec_num_heads=4, **_DESCRIPTORS),
}

for _name, _config in PRESETS.items():
    BACKBONES.add(_name, make_preset(_name, _config, Mast3rBackbone, PRESETS))


@BACKBONES.register("mast3r")
def mast3r(pretrained: Optional[str] = None, **kwargs: Any) -> Mast3rBackbone:
    """The MASt3R family: the architecture of ``pretrained`` (its ``args.model`` or ``config.json``), or the official
    ``AsymmetricMASt3R`` keyword arguments."""
    return build_family(Mast3rBackbone, PRESETS, pretrained, **kwargs)
