"""The nested architecture description of a π³ (Pi3) model, with the official checkpoint's values as defaults.

The description has the form the golden files record under ``config``::

    {"patch_size": 14, "rope_freq": 100.0, "num_register_tokens": 5,
     "encoder": {...}, "decoder": {...}, "point_decoder": {...}, "camera_decoder": {...}}

``conf_decoder`` is always built like ``point_decoder`` (the official model deep-copies it). The official
constructor arguments, which a Hugging Face ``config.json`` holds (``pos_type='rope100'``, ``decoder_size``),
are accepted too and translated by :func:`from_constructor_kwargs`.
"""

from __future__ import annotations

import re
from typing import Any, Dict, Mapping, Optional

from ..vggt.config import merge_known

__all__ = ["PI3_CONFIG", "resolve_config", "from_constructor_kwargs"]

PI3_CONFIG: Dict[str, Any] = {
    "patch_size": 14,
    "rope_freq": 100.0,
    "num_register_tokens": 5,
    "encoder": {"img_size": 518, "embed_dim": 1024, "depth": 24, "num_heads": 16, "mlp_ratio": 4,
                "num_register_tokens": 4, "init_values": 1.0, "ffn_layer": "mlp", "block_chunks": 0,
                "interpolate_antialias": True, "interpolate_offset": 0.0},
    "decoder": {"embed_dim": 1024, "depth": 36, "num_heads": 16, "mlp_ratio": 4, "init_values": 0.01,
                "qk_norm": True},
    "point_decoder": {"dec_embed_dim": 1024, "depth": 5, "num_heads": 16, "mlp_ratio": 4, "out_dim": 1024},
    "camera_decoder": {"dec_embed_dim": 1024, "depth": 5, "num_heads": 16, "mlp_ratio": 4, "out_dim": 512},
}
"""The official ``Pi3()`` (958.7 M parameters): DINOv2 ViT-L/14 with 4 registers, a 36-block decoder."""

# The official decoder_size choices; only 'large' can run (nothing projects the encoder to a narrower decoder).
_DECODER_SIZES = {"small": (384, 24, 6), "base": (768, 24, 12), "large": (1024, 36, 16)}


def from_constructor_kwargs(kwargs: Mapping[str, Any], source: str = "config.json") -> Dict[str, Any]:
    """The partial description that the official ``Pi3(pos_type=..., decoder_size=...)`` arguments mean."""
    unknown = sorted(set(kwargs) - {"pos_type", "decoder_size"})
    if unknown:
        raise ValueError(f"{source}: unknown Pi3 constructor argument(s) {', '.join(unknown)}; "
                         "known: decoder_size, pos_type")
    partial: Dict[str, Any] = {}
    pos_type = kwargs.get("pos_type", "rope100")
    match = re.fullmatch(r"rope(\d+(?:\.\d*)?)", str(pos_type))
    if not match:
        raise ValueError(f"{source}: pos_type must be 'rope<frequency>' such as 'rope100', got {pos_type!r} "
                         "(the official model raises NotImplementedError for anything else)")
    partial["rope_freq"] = float(match.group(1))
    size = kwargs.get("decoder_size", "large")
    if size not in _DECODER_SIZES:
        raise ValueError(f"{source}: decoder_size must be one of {', '.join(_DECODER_SIZES)}, got {size!r}")
    if size != "large":
        raise ValueError(f"{source}: decoder_size={size!r} cannot run in the official model either (no "
                         "projection from the 1024-wide encoder to a narrower decoder); only 'large' is supported")
    return partial


def resolve_config(config: Optional[Mapping[str, Any]] = None, **overrides: Any) -> Dict[str, Any]:
    """Merge ``config`` and then ``overrides`` into :data:`PI3_CONFIG` and check the result.

    Raises:
        ValueError / TypeError: unknown keys, wrong types or sizes that cannot fit together, naming the key.
    """
    resolved = merge_known(merge_known(PI3_CONFIG, config or {}, "config", "π³"), overrides, "config", "π³")
    _check(resolved)
    return resolved


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _check_attention(part: Mapping[str, Any], width_key: str, where: str) -> None:
    width, heads, depth = part[width_key], part["num_heads"], part["depth"]
    for name, value in ((width_key, width), ("num_heads", heads), ("depth", depth)):
        _require(isinstance(value, int) and not isinstance(value, bool) and value > 0,
                 f"π³ {where}.{name} must be a positive int, got {value!r}")
    _require(width % heads == 0, f"π³ {where}.{width_key} {width} is not divisible by {where}.num_heads {heads}")


def _check(config: Dict[str, Any]) -> None:
    patch = config["patch_size"]
    _require(isinstance(patch, int) and patch > 0, f"π³ patch_size must be a positive int, got {patch!r}")
    _require(config["rope_freq"] > 0, f"π³ rope_freq must be positive, got {config['rope_freq']!r}")
    _require(isinstance(config["num_register_tokens"], int) and config["num_register_tokens"] >= 0,
             f"π³ num_register_tokens must be an int >= 0, got {config['num_register_tokens']!r}")
    encoder, decoder = config["encoder"], config["decoder"]
    _check_attention(encoder, "embed_dim", "encoder")
    _require(encoder["ffn_layer"] == "mlp", f"π³ encoder.ffn_layer {encoder['ffn_layer']!r} is not supported "
             "(only 'mlp')")
    _require(encoder["block_chunks"] == 0,
             f"π³ encoder.block_chunks must be 0 (unchunked block keys), got {encoder['block_chunks']!r}")
    _require(isinstance(encoder["img_size"], int) and encoder["img_size"] >= patch,
             f"π³ encoder.img_size (the side of the position table, in px) must be an int >= patch_size={patch}, "
             f"got {encoder['img_size']!r}")
    _check_attention(decoder, "embed_dim", "decoder")
    _require(decoder["embed_dim"] == encoder["embed_dim"],
             f"π³ decoder.embed_dim ({decoder['embed_dim']}) must equal encoder.embed_dim ({encoder['embed_dim']}): "
             "nothing projects the encoder tokens to the decoder width")
    _require(decoder["depth"] >= 2, f"π³ decoder.depth must be >= 2 (the heads read the last two blocks), "
             f"got {decoder['depth']}")
    for name, part, width_key in (("decoder", decoder, "embed_dim"), ("point_decoder", config["point_decoder"],
                                  "dec_embed_dim"), ("camera_decoder", config["camera_decoder"], "dec_embed_dim")):
        if name != "decoder":
            _check_attention(part, width_key, name)
        head_dim = part[width_key] // part["num_heads"]
        _require(head_dim % 4 == 0, f"π³ 2D RoPE needs a head dimension divisible by 4; {name} has "
                 f"{part[width_key]} / {part['num_heads']} = {head_dim}")
