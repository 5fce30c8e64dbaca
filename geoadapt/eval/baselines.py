"""Baselines that know nothing, so that a model's score can be read against them: constant depth and no motion.

>>> import torch
>>> out = ConstantDepth()(torch.rand(1, 2, 3, 4, 6))
>>> out.points.shape, float(out.points[..., 2].min()), float(out.points[..., :2].abs().max())
(torch.Size([1, 2, 4, 6, 3]), 1.0, 0.0)
"""

from __future__ import annotations

from collections import defaultdict

import torch

from geoadapt import GeometryBackbone, GeometryOutput
from geoadapt.geometry import rotation_angle, se3_inverse

__all__ = ["ConstantDepth", "no_motion_rotation_error"]


class ConstantDepth(GeometryBackbone):
    """Every pixel at depth 1 in every view: after the depth protocol's median scaling it scores the median ground
    truth, and its two views never move, so it is also the no-motion baseline of the point maps."""

    def __init__(self) -> None:
        super().__init__()
        self.anchor = torch.nn.Parameter(torch.zeros(()), requires_grad=False)  # gives the model a device

    @property
    def patch_size(self) -> int:
        return 1

    def forward(self, images: torch.Tensor) -> GeometryOutput:
        batch, views, _, height, width = images.shape
        points = torch.zeros(batch, views, height, width, 3, device=images.device)
        points[..., 2] = 1.0
        return GeometryOutput(points=points, conf=torch.ones(batch, views, height, width, device=images.device))


def no_motion_rotation_error(dataset) -> float:
    """The pose protocol's RPE rotation error (degrees) of a model that predicts no motion: per sequence the RMS of
    the true rotation angle per pair, averaged over sequences as the protocol averages its RPE.

    ``dataset[i]`` holds ``world_from_cam [2, 4, 4]`` of one pair and its ``sequence`` name.
    """
    angles = defaultdict(list)
    for index in range(len(dataset)):
        sample = dataset[index]
        relative = se3_inverse(sample["world_from_cam"][0].double()) @ sample["world_from_cam"][1].double()
        angles[sample["sequence"]].append(torch.rad2deg(rotation_angle(relative[:3, :3])))
    per_sequence = [torch.stack(values).square().mean().sqrt() for values in angles.values()]
    return float(torch.stack(per_sequence).mean())
