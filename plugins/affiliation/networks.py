"""The affiliation networks of ColonAdapter (after AF-SfMLearner): optical flow, appearance and pose.

They train alongside the backbone and are dropped after training. Each can be replaced by a user's own
``nn.Module`` that keeps the small interface below (documented in ``docs/objective.md``):

- flow net: ``forward(source [B, 3, H, W], target [B, 3, H, W]) -> sequence of flows [B, 2, H, W]``, finest
  scale first, at full resolution, in pixels, channels (dx, dy), living on the *target* grid and pointing into the
  source, so that ``flow_warp(source, flow)`` registers the source onto the target. A net with a single
  output (e.g. RAFT) returns a one-element sequence; coarser scales then reuse it.
- appearance net: ``forward(registered [B, 3, H, W], target [B, 3, H, W]) -> sequence of [B, 3, H, W]`` in
  [-1, 1], finest first, at full resolution: the brightness change to add to the target.
- pose net: ``forward(first [B, 3, H, W], second [B, 3, H, W]) -> second_from_first [B, 4, 4]``: the rigid
  transform from the first frame's camera coordinates to the second's (conventions: geoadapt.conventions).

Images are RGB in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from geoadapt.checks import check_in_range, check_same_shape, check_shape
from geoadapt.geometry import axis_angle_to_matrix, se3_from_rotation_translation
from geoadapt.registry import NETWORKS

from .decoder import UNetDecoder
from .encoder import PairEncoder, PairEncoderConfig

__all__ = [
    "DensePairNetConfig",
    "FlowNetConfig",
    "FlowNet",
    "AppearanceNetConfig",
    "AppearanceNet",
    "PoseNetConfig",
    "PoseNet",
]


def _check_pair(first: torch.Tensor, second: torch.Tensor, first_name: str, second_name: str) -> None:
    check_shape(first, first_name, "B 3 H W")
    check_same_shape(first, second, first_name, second_name)


def _to_full_resolution(outputs: dict, size: Tuple[int, int]) -> List[torch.Tensor]:
    # Magnitudes are not rescaled: as in AF-SfMLearner, each scale's head learns in the units it is used in.
    return [F.interpolate(outputs[s], size=size, mode="bilinear", align_corners=True) for s in sorted(outputs)]


@dataclass
class DensePairNetConfig:
    """A ResNet on an image pair plus a U-Net decoder with a head per scale (the flow and appearance nets).

    Attributes:
        encoder: the pair encoder (timm name and optional local weights file).
        scales: number of outputs (1/2^s resolution each, returned upsampled to full resolution).
        decoder_channels: U-Net widths per encoder level, finest first.
    """

    encoder: PairEncoderConfig = field(default_factory=PairEncoderConfig)
    scales: int = 4
    decoder_channels: Tuple[int, ...] = (16, 32, 64, 128, 256)

    def __post_init__(self) -> None:
        if isinstance(self.encoder, dict):
            self.encoder = PairEncoderConfig(**self.encoder)
        self.decoder_channels = tuple(self.decoder_channels)
        check_in_range(self.scales, f"{type(self).__name__}.scales", 1, 5)


class _DensePairNet(nn.Module):
    """``forward(first, second) -> [output_s [B, C, H, W] for s in scales]`` at full resolution."""

    def __init__(self, config: DensePairNetConfig, out_channels: int, activation: Optional[nn.Module] = None,
                 head_init_std: Optional[float] = None) -> None:
        super().__init__()
        self.config = config
        self.encoder = PairEncoder(config.encoder, where=type(self).__name__)
        self.decoder = UNetDecoder(self.encoder.channels, out_channels, config.scales, config.decoder_channels,
                                   activation=activation, head_init_std=head_init_std)

    def _predict(self, first: torch.Tensor, second: torch.Tensor, names: Tuple[str, str]) -> List[torch.Tensor]:
        _check_pair(first, second, *names)
        size = tuple(second.shape[-2:])
        return _to_full_resolution(self.decoder(self.encoder(first, second), size), size)


@dataclass
class FlowNetConfig(DensePairNetConfig):
    """Optical-flow ("position") net: ResNet on [source, target], U-Net decoder, a 2-channel flow head per scale.

    Attributes:
        head_init_std: std of the flow heads' initial weights (tiny, so the initial flow is about zero; 1e-5).
    """

    head_init_std: float = 1e-5

    def __post_init__(self) -> None:
        super().__post_init__()
        check_in_range(self.head_init_std, "FlowNetConfig.head_init_std", 0.0)


@NETWORKS.register("affiliation_flow")
class FlowNet(_DensePairNet):
    """``forward(source, target) -> [flow_s [B, 2, H, W] for s in scales]`` (see the module docstring)."""

    config_class = FlowNetConfig

    def __init__(self, config: Optional[FlowNetConfig] = None) -> None:
        config = config if config is not None else FlowNetConfig()
        super().__init__(config, 2, head_init_std=config.head_init_std)

    def forward(self, source: torch.Tensor, target: torch.Tensor) -> List[torch.Tensor]:
        return self._predict(source, target, ("source", "target"))


@dataclass
class AppearanceNetConfig(DensePairNetConfig):
    """Appearance ("transform") net: ResNet on [registered source, target], U-Net decoder, tanh heads."""


@NETWORKS.register("affiliation_appearance")
class AppearanceNet(_DensePairNet):
    """``forward(registered, target) -> [appearance_s [B, 3, H, W] in [-1, 1] for s in scales]``."""

    config_class = AppearanceNetConfig

    def __init__(self, config: Optional[AppearanceNetConfig] = None) -> None:
        super().__init__(config if config is not None else AppearanceNetConfig(), 3, activation=nn.Tanh())

    def forward(self, registered: torch.Tensor, target: torch.Tensor) -> List[torch.Tensor]:
        return self._predict(registered, target, ("registered", "target"))


@dataclass
class PoseNetConfig:
    """Pose net: ResNet on [first, second] plus a Monodepth2-style pose decoder (axis-angle and translation).

    Attributes:
        encoder: the pair encoder (timm name and optional local weights file).
        channels: width of the decoder's convolutions (Monodepth2: 256).
        output_scale: factor on the raw 6-vector, so that the initial motion is near identity (Monodepth2: 0.001).
    """

    encoder: PairEncoderConfig = field(default_factory=PairEncoderConfig)
    channels: int = 256
    output_scale: float = 0.001

    def __post_init__(self) -> None:
        if isinstance(self.encoder, dict):
            self.encoder = PairEncoderConfig(**self.encoder)
        check_in_range(self.channels, "PoseNetConfig.channels", 1)
        check_in_range(self.output_scale, "PoseNetConfig.output_scale", 0.0, low_inclusive=False)


@NETWORKS.register("affiliation_pose")
class PoseNet(nn.Module):
    """``forward(first, second) -> second_from_first [B, 4, 4]``; ``motion(first, second)`` gives the 6-vector.

    Feed the pair in time order (earlier, later), as Monodepth2 does; the opposite direction is the inverse.
    """

    config_class = PoseNetConfig

    def __init__(self, config: Optional[PoseNetConfig] = None) -> None:
        super().__init__()
        self.config = config if config is not None else PoseNetConfig()
        self.encoder = PairEncoder(self.config.encoder, where=type(self).__name__)
        width = self.config.channels
        self.decoder = nn.Sequential(
            nn.Conv2d(self.encoder.channels[-1], width, 1), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(width, 6, 1),
        )

    def motion(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """``[B, 6]``: axis-angle (radians) then translation of ``second_from_first``."""
        _check_pair(first, second, "first", "second")
        coarsest = self.encoder(first, second)[-1]
        return self.decoder(coarsest).mean(dim=(2, 3)) * self.config.output_scale

    def forward(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        motion = self.motion(first, second)
        return se3_from_rotation_translation(axis_angle_to_matrix(motion[:, :3]), motion[:, 3:])
