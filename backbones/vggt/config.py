"""The nested architecture description of a VGGT model, with the VGGT-1B values as defaults.

The description has the form the golden files record under ``config``::

    {"img_size": 518, "patch_size": 14, "embed_dim": 1024,
     "patch_embed": {...}, "aggregator": {...}, "camera_head": {...},
     "depth_head": {...}, "point_head": {...}, "track_head": {"feature_extractor": {...}, ...}}

:func:`resolve_config` merges a partial description into the defaults (nested dicts merge key by key),
rejects unknown keys and inconsistent sizes with a clear error, and returns a complete plain dict. The flat
constructor arguments of the official ``VGGT`` class (``img_size``, ``patch_size``, ``embed_dim``,
``enable_camera``, ``enable_point``, ``enable_depth``, ``enable_track``), which is what a Hugging Face
``config.json`` of ``facebook/VGGT-1B`` holds, are part of the same description.
"""

from __future__ import annotations

import copy
from typing import Any, Dict, Mapping, Tuple

__all__ = ["VGGT_1B_CONFIG", "resolve_config", "merge_partial", "merge_known", "IGNORED_KEYS"]

_DPT_DEFAULTS: Dict[str, Any] = {
    "dim_in": 2048,
    "conf_activation": "expp1",
    "features": 256,
    "out_channels": [256, 512, 1024, 1024],
    "intermediate_layer_idx": [4, 11, 17, 23],
    "pos_embed": True,
    "down_ratio": 1,
}

VGGT_1B_CONFIG: Dict[str, Any] = {
    "img_size": 518,
    "patch_size": 14,
    "embed_dim": 1024,
    "enable_camera": True,
    "enable_point": True,
    "enable_depth": True,
    "enable_track": True,
    "patch_embed": {
        "type": "dinov2_vit",  # or "conv": a bare 14x14 conv, as the official Aggregator(patch_embed="conv")
        "embed_dim": 1024,
        "depth": 24,
        "num_heads": 16,
        "mlp_ratio": 4.0,
        "num_register_tokens": 4,
        "ffn_layer": "mlp",
        "qkv_bias": True,
        "proj_bias": True,
        "ffn_bias": True,
        "qk_norm": False,
        "init_values": 1.0,
        "interpolate_antialias": True,
        "interpolate_offset": 0.0,
        "block_chunks": 0,
        "layernorm_eps": 1e-6,
    },
    "aggregator": {
        "depth": 24,
        "num_heads": 16,
        "mlp_ratio": 4.0,
        "num_register_tokens": 4,
        "qkv_bias": True,
        "proj_bias": True,
        "ffn_bias": True,
        "aa_order": ["frame", "global"],
        "aa_block_size": 1,
        "qk_norm": True,
        "rope_freq": 100,
        "init_values": 0.01,
        "cached_layer_indices": [4, 11, 17, 23],
    },
    "camera_head": {
        "dim_in": 2048,
        "trunk_depth": 4,
        "pose_encoding_type": "absT_quaR_FoV",
        "num_heads": 16,
        "mlp_ratio": 4,
        "init_values": 0.01,
        "trans_act": "linear",
        "quat_act": "linear",
        "fl_act": "relu",
        "num_iterations": 4,
    },
    "depth_head": {**_DPT_DEFAULTS, "output_dim": 2, "activation": "exp"},
    "point_head": {**_DPT_DEFAULTS, "output_dim": 4, "activation": "inv_log"},
    "track_head": {
        "dim_in": 2048,
        "features": 128,
        "iters": 4,
        "predict_conf": True,
        "stride": 2,
        "corr_levels": 7,
        "corr_radius": 4,
        "hidden_size": 384,
        "tracker_depth": 6,
        "tracker_num_heads": 8,
        "num_virtual_tracks": 64,
        "max_scale": 518,
        "use_spaceatt": True,
        "feature_extractor": {
            "features": 128,
            "out_channels": [256, 512, 1024, 1024],
            "intermediate_layer_idx": [4, 11, 17, 23],
            "feature_only": True,
            "down_ratio": 2,
            "pos_embed": False,
        },
    },
}
"""The architecture of ``VGGT()`` (facebook/VGGT-1B)."""

IGNORED_KEYS = ("seed", "input")
"""Provenance entries of the golden files' ``config`` (weight seed, call sizes); accepted and ignored."""

_ACTIVATIONS = ("exp", "inv_log", "linear", "relu", "sigmoid", "norm_exp", "norm", "xy_inv_log")
_CONF_ACTIVATIONS = ("expp1", "expp0", "sigmoid")
_POSE_ACTIVATIONS = ("linear", "inv_log", "exp", "relu")


def merge_partial(first: Mapping[str, Any], second: Mapping[str, Any]) -> Dict[str, Any]:
    """``first`` updated by ``second``, nested dicts merged key by key (neither is checked nor modified)."""
    merged = copy.deepcopy(dict(first))
    for key, value in second.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge_partial(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def merge_known(defaults: Mapping[str, Any], given: Mapping[str, Any], where: str, family: str = "VGGT",
                ignored: Tuple[str, ...] = ()) -> Dict[str, Any]:
    """``defaults`` updated by ``given``, nested dicts key by key; a key ``defaults`` lacks is an error naming its
    path (``where.key``), except the top-level ``ignored`` ones, which are dropped."""
    merged = copy.deepcopy(dict(defaults))
    for key, value in given.items():
        if key not in defaults:
            if where == "config" and key in ignored:
                continue
            raise ValueError(f"unknown {family} {where} key {key!r}; valid keys: {', '.join(sorted(defaults))}")
        if isinstance(defaults[key], Mapping):
            if not isinstance(value, Mapping):
                raise TypeError(f"{family} {where}.{key} must be a dict, got {type(value).__name__}")
            merged[key] = merge_known(defaults[key], value, f"{where}.{key}", family)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _merge(defaults: Mapping[str, Any], given: Mapping[str, Any], where: str) -> Dict[str, Any]:
    return merge_known(defaults, given, where, "VGGT", IGNORED_KEYS)


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def resolve_config(config: Mapping[str, Any] = None, **overrides: Any) -> Dict[str, Any]:
    """Merge ``config`` and then ``overrides`` into :data:`VGGT_1B_CONFIG` and check the result.

    Derived sizes left at the 1B defaults follow the given ones: a description that sets ``embed_dim`` but not
    ``patch_embed.embed_dim`` or a head's ``dim_in`` gets ``embed_dim`` and ``2 * embed_dim`` there.

    Raises:
        ValueError / TypeError: unknown keys, wrong types or sizes that cannot fit together, naming the key.
    """
    given = _merge(_merge(VGGT_1B_CONFIG, config or {}, "config"), overrides, "config")
    raw = {**(config or {}), **overrides}
    embed_dim = given["embed_dim"]
    if "embed_dim" not in raw.get("patch_embed", {}):
        given["patch_embed"]["embed_dim"] = embed_dim
    for head in ("camera_head", "depth_head", "point_head", "track_head"):
        if "dim_in" not in raw.get(head, {}):
            given[head]["dim_in"] = 2 * embed_dim
    _check(given)
    return given


def _check(config: Dict[str, Any]) -> None:
    embed_dim, patch = config["embed_dim"], config["patch_size"]
    patch_embed, aggregator = config["patch_embed"], config["aggregator"]
    _require(isinstance(patch, int) and patch > 0, f"VGGT patch_size must be a positive int, got {patch!r}")
    _require(isinstance(config["img_size"], int) and config["img_size"] >= patch,
             f"VGGT img_size (the side of the ViT position table, in px) must be an int >= patch_size={patch}, "
             f"got {config['img_size']!r}")
    _require(patch_embed["type"] in ("dinov2_vit", "conv"),
             f"VGGT patch_embed.type must be 'dinov2_vit' or 'conv', got {patch_embed['type']!r}")
    _require(patch_embed["embed_dim"] == embed_dim,
             f"VGGT patch_embed.embed_dim ({patch_embed['embed_dim']}) must equal embed_dim ({embed_dim}): the "
             "aggregator concatenates its tokens with the patch tokens")
    if patch_embed["type"] == "dinov2_vit":
        _require(patch_embed["ffn_layer"] == "mlp",
                 f"VGGT patch_embed.ffn_layer {patch_embed['ffn_layer']!r} is not supported (only 'mlp')")
        _require(patch_embed["block_chunks"] == 0,
                 f"VGGT patch_embed.block_chunks must be 0 (unchunked block keys), got {patch_embed['block_chunks']}")
        _require(embed_dim % patch_embed["num_heads"] == 0,
                 f"VGGT embed_dim {embed_dim} is not divisible by patch_embed.num_heads {patch_embed['num_heads']}")
    depth = aggregator["depth"]
    _require(depth >= 1, f"VGGT aggregator.depth must be >= 1, got {depth}")
    _require(embed_dim % aggregator["num_heads"] == 0,
             f"VGGT embed_dim {embed_dim} is not divisible by aggregator.num_heads {aggregator['num_heads']}")
    _require(aggregator["rope_freq"] <= 0 or (embed_dim // aggregator["num_heads"]) % 4 == 0,
             f"VGGT 2D RoPE needs head_dim divisible by 4, got {embed_dim // aggregator['num_heads']}")
    _require(depth % aggregator["aa_block_size"] == 0,
             f"VGGT aggregator.depth ({depth}) must be divisible by aa_block_size ({aggregator['aa_block_size']})")
    _require(sorted(aggregator["aa_order"]) == ["frame", "global"],
             f"VGGT aggregator.aa_order must hold 'frame' and 'global' once each, got {aggregator['aa_order']!r}")
    _require(all(0 <= i < depth for i in aggregator["cached_layer_indices"]),
             f"VGGT aggregator.cached_layer_indices {aggregator['cached_layer_indices']} must lie in 0..{depth - 1}")
    camera = config["camera_head"]
    _require(camera["pose_encoding_type"] == "absT_quaR_FoV",
             f"VGGT camera_head.pose_encoding_type must be 'absT_quaR_FoV', got {camera['pose_encoding_type']!r}")
    for name in ("trans_act", "quat_act", "fl_act"):
        _require(camera[name] in _POSE_ACTIVATIONS,
                 f"VGGT camera_head.{name} must be one of {_POSE_ACTIVATIONS}, got {camera[name]!r}")
    _require(camera["dim_in"] % camera["num_heads"] == 0,
             f"VGGT camera_head.dim_in {camera['dim_in']} is not divisible by camera_head.num_heads "
             f"{camera['num_heads']}")
    for head in ("camera_head", "depth_head", "point_head", "track_head"):
        _require(config[head]["dim_in"] == 2 * embed_dim,
                 f"VGGT {head}.dim_in ({config[head]['dim_in']}) must be 2 * embed_dim ({2 * embed_dim}): the "
                 "heads read frame and global tokens concatenated")
    dpts = {"depth_head": config["depth_head"], "point_head": config["point_head"],
            "track_head.feature_extractor": config["track_head"]["feature_extractor"]}
    for name, dpt in dpts.items():
        _require(len(dpt["out_channels"]) == 4 and len(dpt["intermediate_layer_idx"]) == 4,
                 f"VGGT {name} needs 4 out_channels and 4 intermediate_layer_idx, got {dpt['out_channels']} and "
                 f"{dpt['intermediate_layer_idx']}")
        _require(all(-depth <= i < depth for i in dpt["intermediate_layer_idx"]),
                 f"VGGT {name}.intermediate_layer_idx {dpt['intermediate_layer_idx']} must index the {depth} "
                 "aggregator layers")
    for name in ("depth_head", "point_head"):
        widths = list(config[name]["out_channels"]) + [config[name]["features"] // 2]
        _require(not config[name]["pos_embed"] or all(w % 4 == 0 for w in widths),
                 f"VGGT {name} adds a sin-cos UV embedding, so its out_channels and features / 2 must be multiples "
                 f"of 4, got out_channels {config[name]['out_channels']} and features {config[name]['features']}")
        _require(config[name]["activation"] in _ACTIVATIONS,
                 f"VGGT {name}.activation must be one of {_ACTIVATIONS}, got {config[name]['activation']!r}")
        _require(config[name]["conf_activation"] in _CONF_ACTIVATIONS,
                 f"VGGT {name}.conf_activation must be one of {_CONF_ACTIVATIONS}, got "
                 f"{config[name]['conf_activation']!r}")
    track = config["track_head"]
    _require(track["feature_extractor"]["features"] == track["features"],
             f"VGGT track_head.features ({track['features']}) must equal track_head.feature_extractor.features "
             f"({track['feature_extractor']['features']}): the tracker reads the extractor's maps")
    _require(track["feature_extractor"]["feature_only"],
             "VGGT track_head.feature_extractor.feature_only must be True")
    _require(track["features"] % 4 == 0, f"VGGT track_head.features must be divisible by 4, got {track['features']}")
    _require(track["hidden_size"] % track["tracker_num_heads"] == 0,
             f"VGGT track_head.hidden_size {track['hidden_size']} is not divisible by tracker_num_heads "
             f"{track['tracker_num_heads']}")
    _require(config["enable_point"] or (config["enable_depth"] and config["enable_camera"]),
             "a VGGT backbone needs the point head, or the depth and camera heads, to produce point maps")
