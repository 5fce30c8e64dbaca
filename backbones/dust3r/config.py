"""``Dust3rConfig``: the official ``AsymmetricCroCo3DStereo`` constructor arguments, checked, and their parsers.

Three sources describe a DUSt3R-family architecture, and all end up here:

- keyword arguments (``create_backbone("dust3r", enc_embed_dim=..., ...)``),
- the constructor string an official ``.pth`` stores in ``args.model``, parsed by
  :func:`parse_constructor_string` (a literal parser: no ``eval``),
- the ``config.json`` of a Hugging Face style folder (:meth:`Dust3rConfig.from_kwargs`).

Defaults are the official ones, with one exception: ``pos_embed`` defaults to ``'RoPE100'`` because the
official default ``'cosine'`` (inherited from CroCo) is refused by DUSt3R's own forward pass.
"""

from __future__ import annotations

import ast
import math
import re
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, Dict, Mapping, Tuple, Type, Union

__all__ = ["Dust3rConfig", "ConfigError", "parse_constructor_string", "ARCHITECTURE_FIELDS"]

INF = float("inf")

CONSTRUCTOR_NAME = "AsymmetricCroCo3DStereo"

# Fields that decide the weights or the outputs; the rest (img_size, patch_embed_cls, landscape_only, freeze,
# mask_ratio) change neither at inference (see Dust3rConfig).
ARCHITECTURE_FIELDS = ("patch_size", "enc_embed_dim", "enc_depth", "enc_num_heads", "dec_embed_dim", "dec_depth",
                       "dec_num_heads", "mlp_ratio", "norm_im2_in_dec", "pos_embed", "head_type", "output_mode",
                       "depth_mode", "conf_mode", "dpt_layer_dims", "dpt_feature_dim")

DEPTH_MODES = ("exp", "linear", "square")
CONF_MODES = ("exp", "sigmoid")
PATCH_EMBED_CLASSES = ("PatchEmbedDust3R", "ManyAR_PatchEmbed")
FREEZE_CHOICES = ("none", "mask", "encoder")
# The official DPT head taps the decoder at L*2//4 and L*3//4 and asserts dec_depth > 9.
MIN_DPT_DEC_DEPTH = 10
# The official DPT's widths (create_dpt_head: layer_dims, feature_dim); the official constructor takes no others.
OFFICIAL_DPT_LAYER_DIMS = (96, 192, 384, 768)
OFFICIAL_DPT_FEATURE_DIM = 256
# A DPT of other widths is geoadapt's (the official code cannot build it); its four hooks need only be distinct.
MIN_LIGHT_DPT_DEC_DEPTH = 4


class ConfigError(ValueError):
    """A DUSt3R architecture description that is invalid or that cannot be parsed."""


@dataclass
class Dust3rConfig:
    """The keyword arguments of the official ``AsymmetricCroCo3DStereo`` (official defaults, see module docstring).

    Attributes:
        img_size: training resolution ``(H, W)`` (an int means square). Changes no weight: any H, W that are
            multiples of ``patch_size`` are accepted at inference, as in the official model.
        patch_size: side of the square patches.
        enc_embed_dim, enc_depth, enc_num_heads: ViT encoder width, number of blocks, attention heads.
        dec_embed_dim, dec_depth, dec_num_heads: width, blocks and heads of each of the two decoders.
        mlp_ratio: MLP hidden width over token width.
        norm_im2_in_dec: LayerNorm (``norm_y``) on the other view's tokens before cross-attention.
        pos_embed: ``'RoPE<base>'`` 2D rotary embedding (the official models: ``'RoPE100'``).
        head_type: ``'linear'`` or ``'dpt'``.
        dpt_layer_dims, dpt_feature_dim: the DPT head's widths (its four levels, and its fusion width; the last
            convolution has half of it). The official ones by default, the only ones the official constructor
            builds; smaller ones make a light DPT for small models (written into a constructor string only then).
        output_mode: ``'pts3d'`` (MASt3R-style descriptor heads are not part of this family here).
        depth_mode: ``(mode, vmin, vmax)`` of the point post-processing; mode in exp / linear / square, with
            infinite bounds (the official code asserts them).
        conf_mode: ``(mode, vmin, vmax)`` of the confidence post-processing; mode exp or sigmoid.
        patch_embed_cls, landscape_only: kept for the record. The official loader rewrites every checkpoint to
            ``PatchEmbedDust3R`` with ``landscape_only=False`` before building it, so portrait inputs are
            processed as they are; this implementation always behaves that way.
        freeze: ``'none'``, ``'mask'`` (the unused mask token) or ``'encoder'`` (mask token, patch embedding and
            encoder blocks get ``requires_grad=False``), as in the official model.
        mask_ratio: CroCo pre-training masking ratio; unused by DUSt3R.
    """

    constructor_name: ClassVar[str] = CONSTRUCTOR_NAME
    architecture_fields: ClassVar[Tuple[str, ...]] = ARCHITECTURE_FIELDS
    mode_fields: ClassVar[Tuple[str, ...]] = ("depth_mode", "conf_mode")

    img_size: Tuple[int, int] = (224, 224)
    patch_size: int = 16
    enc_embed_dim: int = 768
    enc_depth: int = 12
    enc_num_heads: int = 12
    dec_embed_dim: int = 512
    dec_depth: int = 8
    dec_num_heads: int = 16
    mlp_ratio: float = 4.0
    norm_im2_in_dec: bool = True
    pos_embed: str = "RoPE100"
    head_type: str = "linear"
    output_mode: str = "pts3d"
    depth_mode: Tuple[str, float, float] = ("exp", -INF, INF)
    conf_mode: Tuple[str, float, float] = ("exp", 1, INF)
    dpt_layer_dims: Tuple[int, int, int, int] = OFFICIAL_DPT_LAYER_DIMS
    dpt_feature_dim: int = OFFICIAL_DPT_FEATURE_DIM
    patch_embed_cls: str = "PatchEmbedDust3R"
    landscape_only: bool = True
    freeze: str = "none"
    mask_ratio: float = 0.9

    def __post_init__(self) -> None:
        if isinstance(self.img_size, int):
            self.img_size = (self.img_size, self.img_size)
        self.img_size = tuple(self.img_size)
        if isinstance(self.dpt_layer_dims, list):
            self.dpt_layer_dims = tuple(self.dpt_layer_dims)
        for name in self.mode_fields:
            if getattr(self, name) is not None:
                setattr(self, name, tuple(getattr(self, name)))
        self._check()

    def _check(self) -> None:
        for name in ("patch_size", "enc_embed_dim", "enc_depth", "enc_num_heads", "dec_embed_dim", "dec_depth",
                     "dec_num_heads"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ConfigError(f"{name} must be a positive int, got {value!r}")
        if len(self.img_size) != 2 or not all(isinstance(s, int) and s > 0 for s in self.img_size):
            raise ConfigError(f"img_size must be an int or a pair of positive ints (H, W), got {self.img_size!r}")
        for prefix in ("enc", "dec"):
            dim, heads = getattr(self, f"{prefix}_embed_dim"), getattr(self, f"{prefix}_num_heads")
            if dim % heads:
                raise ConfigError(f"{prefix}_embed_dim={dim} must be divisible by {prefix}_num_heads={heads}")
            if (dim // heads) % 4:
                raise ConfigError(f"2D RoPE needs a head dimension divisible by 4; {prefix}_embed_dim / "
                                  f"{prefix}_num_heads = {dim} / {heads} = {dim // heads}")
        if not (isinstance(self.mlp_ratio, (int, float)) and self.mlp_ratio > 0):
            raise ConfigError(f"mlp_ratio must be a positive number, got {self.mlp_ratio!r}")
        if not isinstance(self.pos_embed, str) or not re.fullmatch(r"RoPE\d+(\.\d*)?", self.pos_embed):
            hint = (" ('cosine' is CroCo's default, but DUSt3R's forward refuses absolute position embeddings)"
                    if self.pos_embed == "cosine" else "")
            raise ConfigError(f"pos_embed must be 'RoPE<base>' such as 'RoPE100', got {self.pos_embed!r}{hint}")
        self._check_head()
        _check_mode(self.depth_mode, "depth_mode", DEPTH_MODES)
        if not (self.depth_mode[1] == -INF and self.depth_mode[2] == INF):
            raise ConfigError(f"depth_mode bounds must be (-inf, inf) as the official code requires, "
                              f"got {self.depth_mode!r}")
        _check_mode(self.conf_mode, "conf_mode", CONF_MODES)
        if self.patch_embed_cls not in PATCH_EMBED_CLASSES:
            raise ConfigError(f"patch_embed_cls must be one of {PATCH_EMBED_CLASSES}, got {self.patch_embed_cls!r}")
        if self.freeze not in FREEZE_CHOICES:
            raise ConfigError(f"freeze must be one of {FREEZE_CHOICES}, got {self.freeze!r}")

    def _check_head(self) -> None:
        """``head_type`` and ``output_mode`` (a family with other heads overrides this)."""
        if self.head_type not in ("linear", "dpt"):
            raise ConfigError(f"head_type must be 'linear' or 'dpt', got {self.head_type!r}")
        self._check_dpt_depth()
        if self.output_mode != "pts3d":
            raise ConfigError(f"output_mode must be 'pts3d', got {self.output_mode!r} (descriptor heads: use the "
                              "MASt3R family, create_backbone('mast3r', ...))")

    def _check_dpt_depth(self) -> None:
        widths = self.dpt_layer_dims
        if not (isinstance(widths, tuple) and len(widths) == 4 and all(_positive_int(w) for w in widths)):
            raise ConfigError(f"dpt_layer_dims must be four positive ints, got {widths!r}")
        if not (_positive_int(self.dpt_feature_dim) and self.dpt_feature_dim % 2 == 0):
            raise ConfigError(f"dpt_feature_dim must be a positive even int, got {self.dpt_feature_dim!r}")
        if not self.head_type.endswith("dpt"):
            return
        if self.official_dpt_widths:
            minimum, why = MIN_DPT_DEC_DEPTH, "as the official code asserts; its hooks are [0, L*2//4, L*3//4, L]"
        else:
            minimum, why = MIN_LIGHT_DPT_DEC_DEPTH, "a light DPT's four hooks [0, L*2//4, L*3//4, L] must differ"
        if self.dec_depth < minimum:
            raise ConfigError(f"head_type={self.head_type!r} needs dec_depth >= {minimum} ({why}), "
                              f"got dec_depth={self.dec_depth}")

    @property
    def official_dpt_widths(self) -> bool:
        """The DPT widths are the official ones (the official constructor knows no others)."""
        return (self.dpt_layer_dims == OFFICIAL_DPT_LAYER_DIMS and self.dpt_feature_dim == OFFICIAL_DPT_FEATURE_DIM)

    @property
    def rope_base(self) -> float:
        return float(self.pos_embed[len("RoPE"):])

    def architecture(self) -> Dict[str, Any]:
        """The fields that decide the weights and the outputs (two configs with equal ones predict the same)."""
        return {name: getattr(self, name) for name in self.architecture_fields}

    def to_dict(self) -> Dict[str, Any]:
        """All fields as plain JSON-able values (tuples become lists; infinities stay floats)."""
        return {name: list(value) if isinstance(value, tuple) else value for name, value in asdict(self).items()}

    def constructor_string(self) -> str:
        """The ``AsymmetricCroCo3DStereo(...)`` string an official checkpoint stores in ``args.model`` (every field,
        so :func:`parse_constructor_string` gives this config back; the DPT widths only where they are not the
        official ones, which the official constructor would refuse)."""
        values = asdict(self)
        if self.official_dpt_widths:
            del values["dpt_layer_dims"], values["dpt_feature_dim"]
        return f"{self.constructor_name}(" + ", ".join(f"{k}={v!r}" for k, v in values.items()) + ")"

    def replace(self, **changes: Any) -> "Dust3rConfig":
        values = asdict(self)
        values.update(changes)
        return type(self).from_kwargs(values)

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any], source: str = "arguments") -> "Dust3rConfig":
        """Build from official keyword arguments; unknown names raise ConfigError naming ``source``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ConfigError(f"{source}: unknown {cls.constructor_name} argument(s) {', '.join(unknown)}; "
                              f"known: {', '.join(sorted(known))}")
        values = dict(kwargs)
        for name in cls.mode_fields:  # config.json may hold "inf" strings if written by hand
            if name in values and isinstance(values[name], (list, tuple)):
                values[name] = tuple(_number_or_text(v) for v in values[name])
        return cls(**values)


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def _number_or_text(value: Any) -> Any:
    if isinstance(value, str) and value.strip().lower() in ("inf", "+inf", "-inf", "infinity", "-infinity"):
        return -INF if value.strip().startswith("-") else INF
    return value


def _check_mode(mode: Any, name: str, choices: Tuple[str, ...]) -> None:
    if (not isinstance(mode, tuple) or len(mode) != 3 or mode[0] not in choices
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in mode[1:])):
        raise ConfigError(f"{name} must be (mode, vmin, vmax) with mode in {choices} and numeric bounds, "
                          f"got {mode!r}")
    if math.isnan(mode[1]) or math.isnan(mode[2]) or mode[1] >= mode[2]:
        raise ConfigError(f"{name} bounds must satisfy vmin < vmax, got {mode!r}")


Literal = Union[str, int, float, bool, None, tuple]


def _literal(node: ast.AST, where: str) -> Literal:
    """The value of a literal expression node: constants, tuples / lists of literals, signed numbers, ``inf``."""
    if isinstance(node, ast.Constant) and isinstance(node.value, (str, int, float, bool, type(None))):
        return node.value
    if isinstance(node, (ast.Tuple, ast.List)):
        return tuple(_literal(element, where) for element in node.elts)
    if isinstance(node, ast.Name) and node.id == "inf":
        return INF
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        value = _literal(node.operand, where)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return -value if isinstance(node.op, ast.USub) else value
    raise ConfigError(f"{where} is not a literal (only strings, numbers, booleans, None, inf and tuples are "
                      f"accepted): {ast.unparse(node)!r}")


def parse_constructor_string(text: str, source: str = "args.model",
                             config_class: Type[Dust3rConfig] = Dust3rConfig) -> Dict[str, Any]:
    """Parse ``"AsymmetricCroCo3DStereo(key=literal, ...)"`` into keyword arguments, without ``eval``.

    Args:
        text: the constructor string an official checkpoint stores in ``args.model``.
        source: what to call it in errors (for example the checkpoint path).
        config_class: the family's config, which names the constructor and its arguments (MASt3R's:
            ``AsymmetricMASt3R``).

    Returns:
        the keyword arguments as Python values (tuples for tuples, ``float('inf')`` for ``inf``).

    Raises:
        ConfigError: not a single call of ``AsymmetricCroCo3DStereo``, positional arguments, ``**`` expansion,
            an unknown keyword, or a value that is not a literal.
    """
    if not isinstance(text, str):
        raise ConfigError(f"{source} must be a string, got {type(text).__name__}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as error:
        raise ConfigError(f"{source} is not a constructor call: {error.msg} in {text!r}") from None
    call = tree.body
    constructor = config_class.constructor_name
    if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)):
        raise ConfigError(f"{source} must be a call such as {constructor}(...), got {text!r}")
    if call.func.id != constructor:
        raise ConfigError(f"{source} builds {call.func.id!r}; only {constructor} is supported by this family "
                          "(AsymmetricMASt3R: create_backbone('mast3r', ...))")
    if call.args:
        raise ConfigError(f"{source}: positional arguments are not accepted, got {len(call.args)} in {text!r}")
    known = {f.name for f in fields(config_class)}
    kwargs: Dict[str, Any] = {}
    for keyword in call.keywords:
        if keyword.arg is None:
            raise ConfigError(f"{source}: '**' expansion is not accepted in {text!r}")
        if keyword.arg not in known:
            raise ConfigError(f"{source}: unknown {constructor} argument {keyword.arg!r}; "
                              f"known: {', '.join(sorted(known))}")
        if keyword.arg in kwargs:
            raise ConfigError(f"{source}: argument {keyword.arg!r} given twice")
        kwargs[keyword.arg] = _literal(keyword.value, f"{source} argument {keyword.arg!r}")
    return kwargs
