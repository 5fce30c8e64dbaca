"""Registering one frame onto another with a flow net: flows both ways, warped images, visibility masks."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List

import torch
from torch import nn

from geoadapt.checks import check_choice
from geoadapt.geometry import flow_warp, forward_backward_consistency, visibility_from_splatting

__all__ = ["OCCLUSION_MODES", "Registration", "register"]

OCCLUSION_MODES = ("splatting", "forward_backward", "both")
"""How visibility is decided: forward splatting of the reverse flow (ColonAdapter), forward-backward
consistency of the two flows, or both together."""


@dataclass
class Registration:
    """A source frame registered onto a target frame, one entry per scale (finest first), all at full resolution.

    Attributes:
        flows: ``[B, 2, H, W]`` flows on the target grid into the source (``flow_warp(source, flow)`` ~ target).
        reverse_flows: ``[B, 2, H, W]`` flows on the source grid into the target.
        registered: ``[B, 3, H, W]`` the source warped onto the target grid by ``flows``.
        visible: ``[B, H, W]`` float, 1 where the target pixel is seen in the source (and inside it).
    """

    flows: List[torch.Tensor]
    reverse_flows: List[torch.Tensor]
    registered: List[torch.Tensor]
    visible: List[torch.Tensor]

    def split(self, size: int) -> List["Registration"]:
        """Cut a registration of stacked pairs (batch ``n * size``) into ``n`` registrations of batch ``size``."""
        parts = [[tensor.split(size) for tensor in values]
                 for values in (self.flows, self.reverse_flows, self.registered, self.visible)]
        count = len(parts[0][0])
        return [Registration(*[[chunks[i] for chunks in field] for field in parts]) for i in range(count)]


def register(flow_net: nn.Module, source: torch.Tensor, target: torch.Tensor, *, scales: int,
             occlusion: str = "splatting", threshold: float = 0.95) -> Registration:
    """Run ``flow_net`` on ``(source, target)`` and ``(target, source)`` and register the source onto the target.

    Args:
        flow_net: a flow net (interface in :mod:`geoadapt.plugins.affiliation.networks`).
        source, target: ``[B, 3, H, W]`` RGB in [0, 1].
        scales: number of scales wanted; a net with fewer outputs has its coarsest output reused.
        occlusion: one of :data:`OCCLUSION_MODES`.
        threshold: splatted mass above which a target pixel counts as visible (ColonAdapter: 0.95).

    Returns:
        a :class:`Registration`. Several pairs can be registered at once by stacking them along the batch
        (then :meth:`Registration.split`): the flow net runs once, on both directions together.
    """
    check_choice(occlusion, "occlusion", OCCLUSION_MODES)
    batch = source.shape[0]
    # Flows in float32 whatever autocast gave: warps and splatting need sub-pixel precision.
    both = [flow.float() for flow in flow_net(torch.cat([source, target]), torch.cat([target, source]))]
    forward = [flow[:batch] for flow in both]
    backward = [flow[batch:] for flow in both]
    flows, reverse_flows, registered, visible = [], [], [], []
    for scale in range(scales):
        flow = forward[min(scale, len(forward) - 1)]
        reverse = backward[min(scale, len(backward) - 1)]
        warped, inside = flow_warp(source, flow)
        mask = inside
        if occlusion in ("splatting", "both"):
            mask = mask & visibility_from_splatting(reverse, threshold=threshold)
        if occlusion in ("forward_backward", "both"):
            mask = mask & forward_backward_consistency(flow, reverse)
        flows.append(flow)
        reverse_flows.append(reverse)
        registered.append(warped)
        visible.append(mask.to(source.dtype))
    return Registration(flows, reverse_flows, registered, visible)
