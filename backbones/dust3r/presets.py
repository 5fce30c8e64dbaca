"""Registered DUSt3R presets (the three official checkpoints plus small test / pretraining models) and the family.

``create_backbone(preset, pretrained=path)`` checks that the file fits the preset (and names the preset that
would fit otherwise); ``create_backbone("dust3r", pretrained=path)`` builds whatever the file describes;
``create_backbone("dust3r", **kwargs)`` takes the official constructor's keyword arguments.
``create_backbone("dust3r_mini", pretrained="bundled")`` loads the weights shipped inside the package (pretrained
here by the recipe ``pretrain_mini``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, Mapping, Optional

from geoadapt.registry import BACKBONES
from geoadapt.weights import CheckpointError

from .config import ARCHITECTURE_FIELDS, Dust3rConfig
from .loading import SHAPE_FIELDS, architecture_differences, build_loaded, infer_config, read_dust3r_checkpoint
from .model import Dust3rBackbone

__all__ = ["PRESETS", "BUNDLED_WEIGHTS", "bundled_weights_path", "fitting_presets"]

_VITL = dict(enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, dec_embed_dim=768, dec_depth=12, dec_num_heads=12)
_TINY = dict(enc_embed_dim=96, enc_depth=2, enc_num_heads=4, dec_embed_dim=64, dec_num_heads=4)

PRESETS: Dict[str, Dust3rConfig] = {
    # The official checkpoints DUSt3R_ViTLarge_BaseDecoder_{224_linear, 512_linear, 512_dpt}.pth.
    "dust3r_vitl_224_linear": Dust3rConfig(img_size=(224, 224), head_type="linear", **_VITL),
    "dust3r_vitl_512_linear": Dust3rConfig(img_size=(512, 512), head_type="linear",
                                           patch_embed_cls="ManyAR_PatchEmbed", **_VITL),
    "dust3r_vitl_512_dpt": Dust3rConfig(img_size=(512, 512), head_type="dpt",
                                        patch_embed_cls="ManyAR_PatchEmbed", **_VITL),
    # Tiny test models with the official module names (the golden cases' architectures).
    "dust3r_tiny": Dust3rConfig(img_size=(64, 64), dec_depth=2, head_type="linear", **_TINY),
    "dust3r_tiny_dpt": Dust3rConfig(img_size=(112, 112), dec_depth=10, head_type="dpt", **_TINY),
    # A small model to pretrain (8x8 token grid at 128 px, a light DPT head, about 6 M parameters).
    "dust3r_mini": Dust3rConfig(img_size=(128, 128), enc_embed_dim=192, enc_depth=6, enc_num_heads=3,
                                dec_embed_dim=128, dec_depth=4, dec_num_heads=4, head_type="dpt",
                                dpt_layer_dims=(32, 48, 64, 96), dpt_feature_dim=48),
}

# Presets whose weights ship as package data (``pretrained="bundled"``), relative to this folder.
BUNDLED_WEIGHTS: Dict[str, str] = {"dust3r_mini": "weights/dust3r_mini.safetensors"}


def bundled_weights_path(preset: str) -> Path:
    """The shipped weights file of ``preset``.

    Raises:
        CheckpointError: the preset ships no weights, or the file is missing from this installation.
    """
    if preset not in BUNDLED_WEIGHTS:
        raise CheckpointError(f"preset {preset!r} ships no bundled weights (pretrained='bundled' works for "
                              f"{', '.join(sorted(BUNDLED_WEIGHTS))}); pass the path of a local checkpoint")
    path = Path(__file__).parent / BUNDLED_WEIGHTS[preset]
    if not path.is_file():
        raise CheckpointError(f"the bundled weights of {preset!r} are missing: expected {path} (a broken "
                              "installation? reinstall geoadapt, or make them with `geoadapt train pretrain_mini`)")
    return path


# What decides whether a file "is" a preset: its architecture and its training resolution.
_PRESET_FIELDS = ARCHITECTURE_FIELDS + ("img_size",)


def fitting_presets(config: Dust3rConfig, names=_PRESET_FIELDS, presets: Mapping[str, Dust3rConfig] = None) -> list:
    """Presets (of ``presets``, default the DUSt3R ones) whose ``names`` fields equal ``config``'s."""
    presets = PRESETS if presets is None else presets
    return [preset for preset, known in presets.items()
            if type(known) is type(config) and not architecture_differences(known, config, names)]


def fit_hint(config: Optional[Dust3rConfig], names=_PRESET_FIELDS, presets: Mapping[str, Dust3rConfig] = None,
             family: str = "dust3r") -> str:
    """The sentence an error ends with: which preset the file fits, or how to build what it describes."""
    if config is None:
        return f"build it with create_backbone({family!r}, pretrained=...) to use the architecture the file describes"
    fits = fitting_presets(config, names, presets)
    if fits:
        return f"the file fits preset {fits[0]!r}"
    return f"no preset fits it: build it with create_backbone({family!r}, pretrained=...)"


def _describe(differences: Dict[str, Any]) -> str:
    return ", ".join(f"{name}: preset {expected!r} vs file {found!r}" for name, (expected, found) in differences.items())


def make_preset(name: str, preset_config: Dust3rConfig, model_class: type = Dust3rBackbone,
                presets: Mapping[str, Dust3rConfig] = None):
    """The factory of preset ``name``: ``build(pretrained=None, **overrides)``, checking that a file fits it.

    ``model_class`` / ``presets``: the family's backbone and preset table (MASt3R reuses this with its own).
    """
    family = model_class.family

    def build(pretrained: Optional[str] = None, **overrides: Any) -> Dust3rBackbone:
        config = preset_config.replace(**overrides) if overrides else preset_config
        if pretrained == "bundled":
            pretrained = str(bundled_weights_path(name))
        checkpoint = read_dust3r_checkpoint(pretrained, type(config)) if pretrained is not None else None
        if checkpoint is not None:
            described = checkpoint.config
            names = _PRESET_FIELDS
            if described is None:  # a bare state dict: compare what its shapes tell
                described = infer_config(checkpoint.state_dict, str(checkpoint.path), type(config),
                                         enc_num_heads=config.enc_num_heads, dec_num_heads=config.dec_num_heads)
                names = SHAPE_FIELDS
            differences = architecture_differences(config, described, names)
            if differences:
                raise CheckpointError(f"{checkpoint.path} does not fit preset {name!r} ({_describe(differences)}); "
                                      f"{fit_hint(described, names, presets, family)}")
        model = model_class(config) if checkpoint is None else build_loaded(config, checkpoint,
                                                                             model_class=model_class)
        model.preset = name
        return model

    build.__name__ = name
    build.__doc__ = f"{family} preset {name!r}: {preset_config.architecture()}"
    return build


for _name, _config in PRESETS.items():
    BACKBONES.add(_name, make_preset(_name, _config))


@BACKBONES.register("dust3r")
def dust3r(pretrained: Optional[str] = None, **kwargs: Any) -> Dust3rBackbone:
    """The DUSt3R family: the architecture of ``pretrained`` (its ``args.model`` or ``config.json``), or ``kwargs``.

    Args:
        pretrained: a local checkpoint; a bare state dict's architecture is inferred from its shapes (pass
            ``enc_num_heads`` / ``dec_num_heads`` / ``pos_embed`` when they differ from the official ones).
        **kwargs: the official ``AsymmetricCroCo3DStereo`` keyword arguments (official defaults). With a
            checkpoint that describes itself, architecture arguments must agree with the file.
    """
    return build_family(Dust3rBackbone, PRESETS, pretrained, **kwargs)


def build_family(model_class: type, presets: Mapping[str, Dust3rConfig], pretrained: Optional[str] = None,
                 **kwargs: Any) -> Dust3rBackbone:
    """A ``model_class`` of the architecture ``pretrained`` describes (or ``kwargs`` say); ``model.preset`` names the
    preset of ``presets`` it fits, else the family."""
    config_class, family = model_class.config_class, model_class.family
    if pretrained is None:
        return model_class(config_class.from_kwargs(kwargs))
    checkpoint = read_dust3r_checkpoint(pretrained, config_class)
    if checkpoint.config is None:
        config = infer_config(checkpoint.state_dict, str(checkpoint.path), config_class, **kwargs)
    else:
        config = checkpoint.config
        if kwargs:
            requested = config.replace(**kwargs)
            differences = architecture_differences(config, requested, config_class.architecture_fields)
            if differences:
                raise CheckpointError(f"arguments contradict {checkpoint.path}: " + ", ".join(
                    f"{name}: file {file_value!r} vs argument {given!r}"
                    for name, (file_value, given) in differences.items()))
            config = requested
    model = build_loaded(config, checkpoint, hint=fit_hint(config, presets=presets, family=family),
                         model_class=model_class)
    fits = fitting_presets(config, presets=presets)
    model.preset = fits[0] if fits else family
    return model
