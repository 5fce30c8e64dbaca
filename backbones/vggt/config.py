"""``VGGTConfig``: the architecture of a VGGT model as typed dataclasses, with the VGGT-1B values as defaults.

The nested form is the one the golden files record under ``config`` and ``create_backbone("vggt", **nested)``
takes::

    {"img_size": 518, "patch_size": 14, "embed_dim": 1024,
     "patch_embed": {...}, "aggregator": {...}, "camera_head": {...},
     "depth_head": {...}, "point_head": {...}, "track_head": {"feature_extractor": {...}, ...}}

:meth:`VGGTConfig.from_nested` merges a partial description into the defaults (nested dicts merge key by key),
rejects unknown keys, wrong types and inconsistent sizes with an error naming the key (``config.aggregator.depth``),
and :meth:`VGGTConfig.to_dict` gives the nested form back. The flat constructor arguments of the official ``VGGT``
class (``img_size``, ``patch_size``, ``embed_dim``, ``enable_camera``, ``enable_point``, ``enable_depth``,
``enable_track``), which is what a Hugging Face ``config.json`` of ``facebook/VGGT-1B`` holds, are top-level
fields of the same description.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, Dict, Mapping, Optional, Tuple

__all__ = ["VGGTConfig", "PatchEmbedConfig", "AggregatorConfig", "CameraHeadConfig", "DPTHeadConfig",
           "FeatureExtractorConfig", "TrackHeadConfig", "VGGT_1B_CONFIG", "merge_partial", "merge_known",
           "IGNORED_KEYS"]

IGNORED_KEYS = ("seed", "input")
"""Provenance entries of the golden files' ``config`` (weight seed, call sizes); accepted and ignored."""

ACTIVATIONS = ("exp", "inv_log", "linear", "relu", "sigmoid", "norm_exp", "norm", "xy_inv_log")
CONF_ACTIVATIONS = ("expp1", "expp0", "sigmoid")
POSE_ACTIVATIONS = ("linear", "inv_log", "exp", "relu")
HEADS = ("camera_head", "depth_head", "point_head", "track_head")
"""The sections that read frame and global tokens concatenated (``dim_in = 2 * embed_dim``)."""


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(f"VGGT {message}")


def _require_choice(value: Any, where: str, choices: Tuple[str, ...]) -> None:
    _require(value in choices, f"{where} must be one of {choices}, got {value!r}")


@dataclass
class PatchEmbedConfig:
    """The frame encoder: DINOv2 ViT (``type='dinov2_vit'``) or a bare patch conv (``'conv'``, the official
    ``Aggregator(patch_embed="conv")``)."""

    type: str = "dinov2_vit"
    embed_dim: int = 1024
    depth: int = 24
    num_heads: int = 16
    mlp_ratio: float = 4.0
    num_register_tokens: int = 4
    ffn_layer: str = "mlp"
    qkv_bias: bool = True
    proj_bias: bool = True
    ffn_bias: bool = True
    qk_norm: bool = False
    init_values: float = 1.0
    interpolate_antialias: bool = True
    interpolate_offset: float = 0.0
    block_chunks: int = 0
    layernorm_eps: float = 1e-6

    def check(self, embed_dim: int) -> None:
        _require_choice(self.type, "patch_embed.type", ("dinov2_vit", "conv"))
        _require(self.embed_dim == embed_dim, f"patch_embed.embed_dim ({self.embed_dim}) must equal embed_dim "
                 f"({embed_dim}): the aggregator concatenates its tokens with the patch tokens")
        if self.type == "conv":
            return
        _require(self.ffn_layer == "mlp", f"patch_embed.ffn_layer {self.ffn_layer!r} is not supported (only 'mlp')")
        _require(self.block_chunks == 0,
                 f"patch_embed.block_chunks must be 0 (unchunked block keys), got {self.block_chunks}")
        _require(embed_dim % self.num_heads == 0,
                 f"embed_dim {embed_dim} is not divisible by patch_embed.num_heads {self.num_heads}")


@dataclass
class AggregatorConfig:
    """The alternating frame / global attention blocks."""

    depth: int = 24
    num_heads: int = 16
    mlp_ratio: float = 4.0
    num_register_tokens: int = 4
    qkv_bias: bool = True
    proj_bias: bool = True
    ffn_bias: bool = True
    aa_order: Tuple[str, ...] = ("frame", "global")
    aa_block_size: int = 1
    qk_norm: bool = True
    rope_freq: float = 100
    init_values: float = 0.01
    cached_layer_indices: Tuple[int, ...] = (4, 11, 17, 23)

    def check(self, embed_dim: int) -> None:
        depth = self.depth
        _require(depth >= 1, f"aggregator.depth must be >= 1, got {depth}")
        _require(embed_dim % self.num_heads == 0,
                 f"embed_dim {embed_dim} is not divisible by aggregator.num_heads {self.num_heads}")
        _require(self.rope_freq <= 0 or (embed_dim // self.num_heads) % 4 == 0,
                 f"2D RoPE needs head_dim divisible by 4, got {embed_dim // self.num_heads}")
        _require(self.aa_block_size >= 1 and depth % self.aa_block_size == 0,
                 f"aggregator.depth ({depth}) must be divisible by aa_block_size ({self.aa_block_size})")
        _require(sorted(self.aa_order) == ["frame", "global"],
                 f"aggregator.aa_order must hold 'frame' and 'global' once each, got {list(self.aa_order)!r}")
        _require(all(0 <= i < depth for i in self.cached_layer_indices),
                 f"aggregator.cached_layer_indices {list(self.cached_layer_indices)} must lie in 0..{depth - 1}")


@dataclass
class CameraHeadConfig:
    """The iterative camera head (pose encoding ``absT_quaR_FoV``)."""

    dim_in: int = 2048
    trunk_depth: int = 4
    pose_encoding_type: str = "absT_quaR_FoV"
    num_heads: int = 16
    mlp_ratio: float = 4
    init_values: float = 0.01
    trans_act: str = "linear"
    quat_act: str = "linear"
    fl_act: str = "relu"
    num_iterations: int = 4

    def check(self) -> None:
        _require_choice(self.pose_encoding_type, "camera_head.pose_encoding_type", ("absT_quaR_FoV",))
        for name in ("trans_act", "quat_act", "fl_act"):
            _require_choice(getattr(self, name), f"camera_head.{name}", POSE_ACTIVATIONS)
        _require(self.dim_in % self.num_heads == 0, f"camera_head.dim_in {self.dim_in} is not divisible by "
                 f"camera_head.num_heads {self.num_heads}")


@dataclass
class DPTLayout:
    """What every DPT of VGGT shares: which aggregator layers it taps and its widths."""

    features: int = 256
    out_channels: Tuple[int, ...] = (256, 512, 1024, 1024)
    intermediate_layer_idx: Tuple[int, ...] = (4, 11, 17, 23)
    pos_embed: bool = True
    down_ratio: int = 1

    def check_layers(self, where: str, depth: int) -> None:
        _require(len(self.out_channels) == 4 and len(self.intermediate_layer_idx) == 4,
                 f"{where} needs 4 out_channels and 4 intermediate_layer_idx, got {list(self.out_channels)} and "
                 f"{list(self.intermediate_layer_idx)}")
        _require(all(-depth <= i < depth for i in self.intermediate_layer_idx),
                 f"{where}.intermediate_layer_idx {list(self.intermediate_layer_idx)} must index the {depth} "
                 "aggregator layers")


@dataclass
class DPTHeadConfig(DPTLayout):
    """A dense head (depth or world points) with its value and confidence activations."""

    dim_in: int = 2048
    output_dim: int = 4
    activation: str = "inv_log"
    conf_activation: str = "expp1"

    def check(self, where: str, depth: int) -> None:
        self.check_layers(where, depth)
        widths = list(self.out_channels) + [self.features // 2]
        _require(not self.pos_embed or all(w % 4 == 0 for w in widths),
                 f"{where} adds a sin-cos UV embedding, so its out_channels and features / 2 must be multiples "
                 f"of 4, got out_channels {list(self.out_channels)} and features {self.features}")
        _require_choice(self.activation, f"{where}.activation", ACTIVATIONS)
        _require_choice(self.conf_activation, f"{where}.conf_activation", CONF_ACTIVATIONS)


@dataclass
class FeatureExtractorConfig(DPTLayout):
    """The track head's DPT, which returns features instead of values."""

    features: int = 128
    feature_only: bool = True
    down_ratio: int = 2
    pos_embed: bool = False


@dataclass
class TrackHeadConfig:
    """The track head: a feature DPT and the iterative tracker."""

    dim_in: int = 2048
    features: int = 128
    iters: int = 4
    predict_conf: bool = True
    stride: int = 2
    corr_levels: int = 7
    corr_radius: int = 4
    hidden_size: int = 384
    tracker_depth: int = 6
    tracker_num_heads: int = 8
    num_virtual_tracks: int = 64
    max_scale: int = 518
    use_spaceatt: bool = True
    feature_extractor: FeatureExtractorConfig = field(default_factory=FeatureExtractorConfig)

    def check(self, depth: int) -> None:
        extractor = self.feature_extractor
        extractor.check_layers("track_head.feature_extractor", depth)
        _require(extractor.features == self.features, f"track_head.features ({self.features}) must equal "
                 f"track_head.feature_extractor.features ({extractor.features}): the tracker reads its maps")
        _require(extractor.feature_only, "track_head.feature_extractor.feature_only must be True")
        _require(self.features % 4 == 0, f"track_head.features must be divisible by 4, got {self.features}")
        _require(self.hidden_size % self.tracker_num_heads == 0, f"track_head.hidden_size {self.hidden_size} is "
                 f"not divisible by tracker_num_heads {self.tracker_num_heads}")


@dataclass
class VGGTConfig:
    """The architecture of ``VGGT()`` (facebook/VGGT-1B) by default; every section can be given in part.

    Attributes:
        img_size: the side of the ViT position table, in px (inputs of other sizes interpolate it).
        patch_size, embed_dim: patch side and token width of the aggregator.
        enable_camera, enable_point, enable_depth, enable_track: which heads exist (and have weights).
        patch_embed, aggregator, camera_head, depth_head, point_head, track_head: the parts' settings.
    """

    img_size: int = 518
    patch_size: int = 14
    embed_dim: int = 1024
    enable_camera: bool = True
    enable_point: bool = True
    enable_depth: bool = True
    enable_track: bool = True
    patch_embed: PatchEmbedConfig = field(default_factory=PatchEmbedConfig)
    aggregator: AggregatorConfig = field(default_factory=AggregatorConfig)
    camera_head: CameraHeadConfig = field(default_factory=CameraHeadConfig)
    depth_head: DPTHeadConfig = field(default_factory=lambda: DPTHeadConfig(output_dim=2, activation="exp"))
    point_head: DPTHeadConfig = field(default_factory=DPTHeadConfig)
    track_head: TrackHeadConfig = field(default_factory=TrackHeadConfig)

    def __post_init__(self) -> None:
        _check_types(self, "config")
        patch, embed_dim, depth = self.patch_size, self.embed_dim, self.aggregator.depth
        _require(patch > 0, f"patch_size must be a positive int, got {patch!r}")
        _require(self.img_size >= patch, f"img_size (the side of the ViT position table, in px) must be an int >= "
                 f"patch_size={patch}, got {self.img_size!r}")
        self.patch_embed.check(embed_dim)
        self.aggregator.check(embed_dim)
        self.camera_head.check()
        for name in HEADS:
            dim_in = getattr(self, name).dim_in
            _require(dim_in == 2 * embed_dim, f"{name}.dim_in ({dim_in}) must be 2 * embed_dim ({2 * embed_dim}): "
                     "the heads read frame and global tokens concatenated")
        self.depth_head.check("depth_head", depth)
        self.point_head.check("point_head", depth)
        self.track_head.check(depth)
        _require(self.enable_point or (self.enable_depth and self.enable_camera),
                 "backbone needs the point head, or the depth and camera heads, to produce point maps")

    def to_dict(self) -> Dict[str, Any]:
        """The nested plain form (lists for sequences), as the golden files and ``model.config`` hold it."""
        return _plain(asdict(self))

    @classmethod
    def from_nested(cls, config: Optional[Mapping[str, Any]] = None, **overrides: Any) -> "VGGTConfig":
        """``config`` and then ``overrides`` merged into the VGGT-1B defaults, checked.

        Derived sizes left out follow the given ones: a description that sets ``embed_dim`` but not
        ``patch_embed.embed_dim`` or a head's ``dim_in`` gets ``embed_dim`` and ``2 * embed_dim`` there.

        Raises:
            ValueError / TypeError: unknown keys, wrong types or sizes that cannot fit together, naming the key.
        """
        if isinstance(config, cls) and not overrides:
            return config
        given = merge_partial(config.to_dict() if isinstance(config, cls) else config or {}, overrides)
        merged = merge_known(VGGT_1B_CONFIG, given, "config", "VGGT", IGNORED_KEYS)
        if "embed_dim" not in given.get("patch_embed", {}):
            merged["patch_embed"]["embed_dim"] = merged["embed_dim"]
        for head in HEADS:
            if "dim_in" not in given.get(head, {}):
                merged[head]["dim_in"] = 2 * merged["embed_dim"]
        return _build(cls, merged)


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    return list(value) if isinstance(value, tuple) else value


_TYPE_CHECKS = {
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an int"),
    "float": (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool), "a number"),
    "bool": (lambda v: isinstance(v, bool), "a bool"),
    "str": (lambda v: isinstance(v, str), "a string"),
    "Tuple[int, ...]": (lambda v: isinstance(v, (list, tuple))
                        and all(isinstance(i, int) and not isinstance(i, bool) for i in v), "a list of ints"),
    "Tuple[str, ...]": (lambda v: isinstance(v, (list, tuple)) and all(isinstance(i, str) for i in v),
                        "a list of strings"),
}


def _check_types(config: Any, where: str) -> None:
    """Every field of the dataclass ``config`` (nested ones too) has its annotated type; errors name the key."""
    for item in fields(config):
        value = getattr(config, item.name)
        if is_dataclass(value):
            _check_types(value, f"{where}.{item.name}")
            continue
        accepts, expected = _TYPE_CHECKS[item.type]
        if not accepts(value):
            raise TypeError(f"VGGT {where}.{item.name} must be {expected}, got {value!r}")


def _build(cls: type, values: Mapping[str, Any]) -> Any:
    """The dataclass ``cls`` from its complete nested form (sections become their dataclasses, lists tuples)."""
    defaults = cls()
    kwargs = {}
    for item in fields(cls):
        value, default = values[item.name], getattr(defaults, item.name)
        if is_dataclass(default):
            kwargs[item.name] = _build(type(default), value)
        else:
            kwargs[item.name] = tuple(value) if isinstance(default, tuple) and isinstance(value, list) else value
    return cls(**kwargs)


VGGT_1B_CONFIG: Dict[str, Any] = VGGTConfig().to_dict()
"""The nested form of ``VGGT()`` (facebook/VGGT-1B)."""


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
