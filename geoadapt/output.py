"""``GeometryOutput``: the one output type of every backbone (conventions: :mod:`geoadapt.conventions`)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Dict, Optional

import torch

from .checks import check_shape

__all__ = ["GeometryOutput"]


@dataclass
class GeometryOutput:
    """Dense geometry predicted for S views.

    Attributes:
        points: ``[B, S, H, W, 3]`` each view's points in the camera frame of view 0.
        conf: ``[B, S, H, W]`` confidence of ``points`` (>= 1 for DUSt3R- and VGGT-style heads).
        depth: ``[B, S, H, W]`` z-depth of each view in its own camera frame, when the backbone predicts it.
        depth_conf: ``[B, S, H, W]`` confidence of ``depth``, when predicted.
        world_from_cam: ``[B, S, 4, 4]`` camera-to-world (world = view 0's camera frame), when predicted.
        intrinsics: ``[B, S, 3, 3]`` pinhole K in pixels of the output resolution, when predicted.
        extras: family-specific outputs (e.g. VGGT's ``pose_enc`` or tracks), never needed by generic code.
    """

    points: torch.Tensor
    conf: torch.Tensor
    depth: Optional[torch.Tensor] = None
    depth_conf: Optional[torch.Tensor] = None
    world_from_cam: Optional[torch.Tensor] = None
    intrinsics: Optional[torch.Tensor] = None
    extras: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        dims = check_shape(self.points, "GeometryOutput.points", "B S H W 3")
        check_shape(self.conf, "GeometryOutput.conf", "B S H W", dims)
        if self.depth is not None:
            check_shape(self.depth, "GeometryOutput.depth", "B S H W", dims)
        if self.depth_conf is not None:
            check_shape(self.depth_conf, "GeometryOutput.depth_conf", "B S H W", dims)
        if self.world_from_cam is not None:
            check_shape(self.world_from_cam, "GeometryOutput.world_from_cam", "B S 4 4", dims)
        if self.intrinsics is not None:
            check_shape(self.intrinsics, "GeometryOutput.intrinsics", "B S 3 3", dims)

    @property
    def num_views(self) -> int:
        return self.points.shape[1]

    @property
    def image_size(self) -> tuple:
        """``(H, W)`` of the dense outputs."""
        return tuple(self.points.shape[2:4])

    def view(self, index: int) -> Dict[str, Optional[torch.Tensor]]:
        """The dense outputs of one view as a dict of ``[B, ...]`` tensors (missing ones are None)."""
        return {f.name: (None if getattr(self, f.name) is None else getattr(self, f.name)[:, index])
                for f in fields(self) if f.name != "extras"}

    def detach(self) -> "GeometryOutput":
        """A copy whose tensors are detached from the graph (extras are kept as they are)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, value in values.items():
            if isinstance(value, torch.Tensor):
                values[name] = value.detach()
        return GeometryOutput(**values)
