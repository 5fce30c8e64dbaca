"""The VGGT camera head: iterative refinement of the 9-number pose encoding from the camera tokens.

Reads the camera token (index 0) of the last aggregator layer, ``[B, S, 2C]``, applies ``token_norm``, then per
iteration: embed the current raw encoding (the learnt ``empty_pose_tokens`` first), adaLN-modulate the tokens
(``gate * (LN(x) * (1 + scale) + shift) + x``), run the ``trunk`` (attention across the S frames), and add
``pose_branch(trunk_norm(.))`` to the raw encoding. Each iteration's activated encoding is returned.
"""

from __future__ import annotations

from typing import List

import torch
import torch.nn.functional as F
from torch import nn

from .attention import Block, Mlp
from .config import CameraHeadConfig

__all__ = ["CameraHead", "activate_pose", "POSE_ENCODING_DIM"]

POSE_ENCODING_DIM = 9


def _activate(values: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "linear":
        return values
    if kind == "inv_log":
        return torch.sign(values) * torch.expm1(values.abs())
    if kind == "exp":
        return values.exp()
    if kind == "relu":
        return F.relu(values)
    raise ValueError(f"unknown pose activation {kind!r}")


def activate_pose(raw: torch.Tensor, trans_act: str = "linear", quat_act: str = "linear",
                  fl_act: str = "linear") -> torch.Tensor:
    """``[..., 9] -> [..., 9]``: activations on translation ``[0:3]``, quaternion ``[3:7]`` and FoV ``[7:9]``."""
    return torch.cat([_activate(raw[..., :3], trans_act), _activate(raw[..., 3:7], quat_act),
                      _activate(raw[..., 7:], fl_act)], dim=-1)


class CameraHead(nn.Module):
    """``camera_head.*`` of the official checkpoint; ``forward(layers) -> list of [B, S, 9]`` per iteration."""

    def __init__(self, config: CameraHeadConfig) -> None:
        super().__init__()
        dim = config.dim_in
        self.trans_act, self.quat_act, self.fl_act = config.trans_act, config.quat_act, config.fl_act
        self.num_iterations = config.num_iterations
        self.trunk = nn.Sequential(*[Block(dim, config.num_heads, config.mlp_ratio, init_values=config.init_values)
                                     for _ in range(config.trunk_depth)])
        self.token_norm = nn.LayerNorm(dim)
        self.trunk_norm = nn.LayerNorm(dim)
        self.empty_pose_tokens = nn.Parameter(torch.zeros(1, 1, POSE_ENCODING_DIM))
        self.embed_pose = nn.Linear(POSE_ENCODING_DIM, dim)
        self.poseLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 3 * dim, bias=True))
        self.adaln_norm = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.pose_branch = Mlp(dim, dim // 2, POSE_ENCODING_DIM)

    def forward(self, layers: List[torch.Tensor], num_iterations: int = None) -> List[torch.Tensor]:
        tokens = self.token_norm(layers[-1][:, :, 0])
        batch, frames, _ = tokens.shape
        raw = None
        encodings = []
        for _ in range(num_iterations or self.num_iterations):
            # The previous estimate is detached: no backpropagation through the refinement steps (as upstream).
            pose = self.empty_pose_tokens.expand(batch, frames, -1) if raw is None else raw.detach()
            shift, scale, gate = self.poseLN_modulation(self.embed_pose(pose)).chunk(3, dim=-1)
            modulated = gate * (self.adaln_norm(tokens) * (1 + scale) + shift) + tokens
            delta = self.pose_branch(self.trunk_norm(self.trunk(modulated)))
            raw = delta if raw is None else raw + delta
            encodings.append(activate_pose(raw, self.trans_act, self.quat_act, self.fl_act))
        return encodings
