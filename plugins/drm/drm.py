"""The Detail Restoration Module (ColonAdapter, RA-L 2025): ResNet features added to a backbone's tokens.

A ResNet (timm, ``features_only``; ResNet-18: five levels at strides 2, 4, 8, 16, 32 with 64, 64, 128, 256, 512
channels) runs once per image stream on the same images. Each level has a projection to the token width and grid::

    level features [N, C_i, H_i, W_i]
      -> average pooling to the token grid (h, w)          (before any convolution: cost independent of H_i, W_i)
      -> 1x1 conv C_i -> C, GroupNorm(1), GELU
      -> 3x3 conv C -> C, GroupNorm(1), GELU               -> [N, C, h, w]

and each injection site a fusion (``plugins/drm/fusion.py``; default ``zero_conv``: a zero-initialised 1x1
convolution added to the tokens). A level coarser than the token grid (stride 32 vs patch 16) is replicated by the
pooling, as in the official code.

Level-to-site mapping: the k-th selected site in forward order gets level ``min(k, last level)``. With
``layers=5`` on DUSt3R that is the official wiring exactly: level 0 at the ``decoder_embed`` output, levels
1, 2, 3, 4, 4 after decoder blocks 0..4, with the same weights for both decoders (both streams).

Input normalisation: the ResNet gets the backbone's ``[0, 1]`` images normalised with the encoder's own
ImageNet mean and std (timm's ``pretrained_cfg``), which is what its ImageNet weights expect (the official code
feeds DUSt3R's ``[-1, 1]`` images instead).

Fixed from the official code: the output projections really start at zero (so attaching changes no output),
the pooling targets the actual token grid (not a hard-coded 14x14), and it comes before the 3x3 convolution.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import torch
import torch.nn.functional as F
from torch import nn

from geoadapt.adapters import check_backbone, install_adapter, register_adapter
from geoadapt.backbone_base import FeatureInjector, GeometryBackbone, InjectionSite

from ..encoders import warn_random_encoder
from ..layer_selection import LayersSpec, layers_record, resolve_layers
from .fusion import DRM_FUSIONS

__all__ = ["DRMConfig", "LevelProjection", "DetailRestorationModule", "drm_schedule", "attach_drm", "install_drm",
           "DRM_PREFIX"]

logger = logging.getLogger(__name__)

DRM_PREFIX = "drm"
"""The sub-module name the DRM is attached under: all its parameters are ``drm.*``."""


@dataclass
class DRMConfig:
    """Configuration of :func:`attach_drm` (what an adapter file records)."""

    layers: LayersSpec = 5
    """N (the site before the first block, if any, plus blocks 0..N-1) or a list of block indices."""
    encoder: str = "resnet18"
    """a timm model name that supports ``features_only``."""
    fusion: str = "zero_conv"
    """a name in ``DRM_FUSIONS``: zero_conv, cbam, feature_exchange."""
    encoder_weights: Optional[str] = None
    """a local weights file for the encoder (timm's pretrained-file route), or None for random init."""

    def __post_init__(self) -> None:
        if self.layers is None:
            raise ValueError("layers must be an int N (the first N blocks) or a list of block indices; got None")
        self.layers = layers_record(self.layers)
        DRM_FUSIONS.get(self.fusion)  # an unknown name raises, listing the valid ones
        if not isinstance(self.encoder, str) or not self.encoder:
            raise ValueError(f"encoder must be a timm model name such as 'resnet18', got {self.encoder!r}")
        if self.encoder_weights is not None:
            self.encoder_weights = os.fspath(self.encoder_weights)
            if not os.path.isfile(self.encoder_weights):
                raise FileNotFoundError(f"encoder_weights file {self.encoder_weights!r} does not exist (geoadapt "
                                        "never downloads: pass a local file, or None for random init)")

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> "DRMConfig":
        """The config to re-attach from a record; the encoder weights then come from the adapter file."""
        return cls(layers=record["layers"], encoder=record["encoder"], fusion=record["fusion"])


def drm_schedule(sites: Sequence[InjectionSite], layers: LayersSpec, num_levels: int,
                 where: str = "the backbone") -> Tuple[Tuple[InjectionSite, int], ...]:
    """The ``(site, level)`` pairs ``layers`` selects, in forward order (see the module docstring).

    Raises:
        ValueError: no sites, or ``layers`` is 0, beyond the sites, or names a block without a site.
    """
    if not sites:
        raise ValueError(f"{where} exposes no injection sites, so the DRM cannot attach "
                         "(a backbone declares them in injection_sites())")
    blocks = sorted({site.block for site in sites if site.block is not None})
    chosen = set(resolve_layers(layers, blocks[-1] + 1 if blocks else 0, where=f"the injection sites of {where}"))
    absent = sorted(chosen - set(blocks))
    if absent:
        raise ValueError(f"layers selects blocks {absent}, which have no injection site in {where} "
                         f"(blocks with sites: {blocks})")
    selected = [site for site in sites if site.block is None or site.block in chosen]
    return tuple((site, min(k, num_levels - 1)) for k, site in enumerate(selected))


class LevelProjection(nn.Module):
    """One ResNet level to the token grid: ``[N, C_i, H_i, W_i] -> [N, C, h, w]`` (pool, 1x1, 3x3; see module doc)."""

    def __init__(self, in_channels: int, dim: int) -> None:
        super().__init__()
        self.proj = nn.Sequential(nn.Conv2d(in_channels, dim, 1), nn.GroupNorm(1, dim), nn.GELU())
        self.spatial = nn.Sequential(nn.Conv2d(dim, dim, 3, padding=1), nn.GroupNorm(1, dim), nn.GELU())

    def forward(self, features: torch.Tensor, grid: Tuple[int, int]) -> torch.Tensor:
        return self.spatial(self.proj(F.adaptive_avg_pool2d(features, grid)))


def _feature_levels(encoder: str) -> int:
    """How many feature levels the timm model ``encoder`` has (built on the meta device: no memory, no weights)."""
    import timm

    with torch.device("meta"):
        return len(timm.create_model(encoder, features_only=True, pretrained=False).feature_info)


class DetailRestorationModule(FeatureInjector):
    """The DRM as a :class:`~geoadapt.backbone_base.FeatureInjector` (see the module docstring).

    Args:
        sites: the backbone's injection sites.
        config: the DRM configuration.
        where: the backbone's name, for errors.
    """

    def __init__(self, sites: Sequence[InjectionSite], config: DRMConfig, where: str = "the backbone") -> None:
        super().__init__()
        import timm

        schedule = drm_schedule(sites, config.layers, _feature_levels(config.encoder), where)
        widths = sorted({site.dim for site, _ in schedule})
        if len(widths) != 1:
            raise ValueError(f"the DRM needs one token width at all selected sites, but {where} has "
                             f"{', '.join(f'{site.name}: {site.dim}' for site, _ in schedule)}")
        dim = widths[0]
        num_levels = max(level for _, level in schedule) + 1
        pretrained = {} if config.encoder_weights is None else {
            "pretrained": True, "pretrained_cfg_overlay": {"file": config.encoder_weights}}
        self.encoder = timm.create_model(config.encoder, features_only=True, out_indices=tuple(range(num_levels)),
                                         **pretrained)
        normalisation = self.encoder.pretrained_cfg
        self.register_buffer("mean", torch.tensor(normalisation["mean"]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(normalisation["std"]).view(1, 3, 1, 1), persistent=False)
        self.levels = nn.ModuleList([LevelProjection(channels, dim)
                                     for channels in self.encoder.feature_info.channels()])
        fusion = DRM_FUSIONS.get(config.fusion)
        self.fusions = nn.ModuleDict({str(site.index): fusion(dim) for site, _ in schedule})
        self.level_of_site: Dict[int, int] = {site.index: level for site, level in schedule}
        self.schedule = {site.name: level for site, level in schedule}

    def encode(self, images: torch.Tensor, grid: Tuple[int, int]) -> List[torch.Tensor]:
        """``images [N, 3, H, W]`` in [0, 1] -> one ``[N, C, h, w]`` map per level."""
        features = self.encoder((images - self.mean) / self.std)
        return [level(feature, grid) for level, feature in zip(self.levels, features)]

    def inject(self, site: InjectionSite, tokens: torch.Tensor, encoded: List[torch.Tensor],
               stream: int) -> torch.Tensor:
        level = self.level_of_site.get(site.index)
        if level is None:
            return tokens
        return self.fusions[str(site.index)](tokens, encoded[level])


def install_drm(model: GeometryBackbone, config: DRMConfig) -> Dict[str, Any]:
    """The install hook of the ``drm`` record: add the DRM as ``config`` says; returns its sites and levels.

    No random-init warning (re-attaching from an adapter file uses it). Attach through :func:`attach_drm` or
    :func:`geoadapt.adapters.install_adapter`, which also record it.
    """
    module = DetailRestorationModule(model.injection_sites(), config, type(model).__name__)
    reference = next((p for p in model.parameters() if p.is_floating_point()), None)
    if reference is not None:
        module.to(device=reference.device, dtype=reference.dtype)
    module.train(model.training)  # an eval-mode model must not update the ResNet's batch-norm statistics
    model.add_injector(DRM_PREFIX, module)
    logger.info("DRM (%s, %s fusion) at %s", config.encoder, config.fusion,
                ", ".join(f"{name} <- level {level}" for name, level in module.schedule.items()))
    return {"injections": dict(module.schedule)}


def attach_drm(model: GeometryBackbone, layers: Union[int, Sequence[int]] = 5, encoder: str = "resnet18",
               fusion: str = "zero_conv", encoder_weights: Optional[Union[str, os.PathLike]] = None
               ) -> GeometryBackbone:
    """Attach the Detail Restoration Module to ``model`` in place, under the prefix ``drm``, and return it.

    Args:
        model: a backbone exposing injection sites (DUSt3R: ``decoder_embed`` and the decoder blocks; VGGT: the
            aggregator blocks).
        layers: N (the site before the first block, if the backbone has one, plus blocks 0..N-1; ``5`` is
            ColonAdapter's wiring) or a list of block indices.
        encoder: the timm CNN (``features_only``) giving the feature levels.
        fusion: ``"zero_conv"`` (default), ``"cbam"`` or ``"feature_exchange"`` (``plugins/drm/fusion.py``).
        encoder_weights: a local file of ImageNet weights for ``encoder``; None means random init (with a
            warning). Nothing is ever downloaded.

    Returns:
        ``model``; its outputs are unchanged until training moves the zero-initialised projections. Only adapter
        parameters (LoRA's and ``drm.*``) require grad afterwards.

    Raises:
        ValueError: no injection sites, ``layers`` out of range (the message names the range), an unknown fusion,
            or a DRM attached already.
    """
    check_backbone(model, "attach_drm")
    config = DRMConfig(layers=layers, encoder=encoder, fusion=fusion, encoder_weights=encoder_weights)
    install_adapter(model, "drm", config)
    if config.encoder_weights is None:
        warn_random_encoder("the DRM", config.encoder, "the recipe key adapters[drm].encoder_weights "
                            "(attach_drm(encoder_weights=...))")
    return model


register_adapter("drm", config_class=DRMConfig, install=install_drm, attach=attach_drm, key_prefix=DRM_PREFIX,
                 config_from_record=DRMConfig.from_record)
