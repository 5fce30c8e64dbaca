"""``Pi3Backbone``: π³ (yyfz/Pi3), the reference-free multi-view geometry model, behind geoadapt's contract.

Pipeline for ``images [B, N, 3, H, W]`` in [0, 1] (H, W multiples of 14), every view treated alike:

1. ImageNet normalisation (the ``image_mean`` / ``image_std`` buffers), then the DINOv2 ``encoder``: patch tokens
   ``[B*N, h*w, C]`` after its final norm.
2. The same ``register_token`` (R of them) prepended to every view; ``decoder`` blocks alternate frame attention
   (even index, ``[B*N, R+h*w, C]``) and global attention (odd index, ``[B, N*(R+h*w), C]``), with 2D RoPE at
   (row+1, col+1) for patches and (0, 0) for registers.
3. The last two blocks concatenated on channels feed ``point_decoder``/``point_head`` (local points, depth
   ``exp(z)``), ``conf_decoder``/``conf_head`` (confidence logit) and ``camera_decoder``/``camera_head``
   (camera-to-world poses in a frame of the model's choosing). Heads run in float32 (float64 stays float64).

``forward`` returns a :class:`~geoadapt.output.GeometryOutput` in the toolkit's conventions: ``points`` in view
0's camera frame (``inv(P_0) P_i`` applied to view i's local points), ``world_from_cam`` = ``inv(P_0) P_i``,
``depth`` = local z, ``conf = 1 + exp(logit)``; ``extras`` holds the official ``local_points``,
``camera_poses`` and ``conf_logit`` (``[B, N, H, W, 1]``) unchanged. :meth:`Pi3Backbone.forward_official`
returns the official dict itself.

Injection sites: after every decoder block ``i`` (name ``decoder.i``, ``block = i``, width ``decoder.embed_dim``),
so ``attach_drm(model, layers=N)`` feeds the first N blocks. Injectors see patch tokens only, ``[B*N, h*w, C]``
aligned with ``images.flatten(0, 1)``, one image stream (``stream = 0``).
"""

from __future__ import annotations

import contextlib
from typing import Any, Dict, List, Mapping, Optional, Tuple

import torch
from torch import nn

from geoadapt.backbone_base import GeometryBackbone, InjectionSite
from geoadapt.checks import check_images
from geoadapt.output import GeometryOutput

from ..vggt.aggregator import IMAGENET_MEAN, IMAGENET_STD
from ..vggt.attention import Block
from ..vggt.patch_embed import DinoViT
from ..vggt.pose_encoding import closed_form_inverse_se3
from ..vggt.rope import RotaryEmbedding2D, patch_positions
from .config import resolve_config
from .heads import LAYER_NORM_EPS, CameraHead, LinearPts3d, TransformerDecoder

__all__ = ["Pi3Backbone", "relative_to_first_view"]

Tables = Tuple[torch.Tensor, ...]


def relative_to_first_view(camera_poses: torch.Tensor, local_points: torch.Tensor) -> Tuple[torch.Tensor, ...]:
    """Official ``camera_poses [B, N, 4, 4]`` and ``local_points [B, N, H, W, 3]`` -> ``(world_from_cam, points)``
    with view 0's camera as the world: ``inv(P_0) P_i`` ``[B, N, 4, 4]`` and the points it maps into that frame."""
    world_from_cam = closed_form_inverse_se3(camera_poses[:, :1]) @ camera_poses
    rotation, translation = world_from_cam[..., :3, :3], world_from_cam[..., :3, 3]
    points = torch.einsum("bnij,bnhwj->bnhwi", rotation, local_points) + translation[:, :, None, None]
    return world_from_cam, points


def _autocast_off(device: torch.device):
    if device.type in ("cpu", "cuda"):
        return torch.autocast(device.type, enabled=False)
    return contextlib.nullcontext()


class Pi3Backbone(GeometryBackbone):
    """π³ with the official module and parameter names (see the module docstring).

    Args:
        config: the nested architecture description (:mod:`geoadapt.backbones.pi3.config`); missing entries take
            the official values.
    """

    family = "pi3"
    multi_view = True

    def __init__(self, config: Optional[Mapping[str, Any]] = None) -> None:
        super().__init__()
        self.config = cfg = resolve_config(config)
        enc, dec, dim = cfg["encoder"], cfg["decoder"], cfg["decoder"]["embed_dim"]
        registers = cfg["num_register_tokens"]
        self.register_token = nn.Parameter(torch.randn(1, 1, registers, dim) * 1e-6)
        self.register_buffer("image_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("image_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
        self.encoder = DinoViT(enc["img_size"], cfg["patch_size"], enc["embed_dim"], enc["depth"], enc["num_heads"],
                               enc["mlp_ratio"], enc["num_register_tokens"], qkv_bias=True, proj_bias=True,
                               ffn_bias=True, qk_norm=False, init_values=enc["init_values"],
                               interpolate_antialias=enc["interpolate_antialias"],
                               interpolate_offset=enc["interpolate_offset"], layernorm_eps=LAYER_NORM_EPS)
        del self.encoder.mask_token  # as the official model: not in its state dict
        self.rope = RotaryEmbedding2D(cfg["rope_freq"])
        self.decoder = nn.ModuleList([
            Block(dim, dec["num_heads"], dec["mlp_ratio"], init_values=dec["init_values"], qk_norm=dec["qk_norm"],
                  rope=True, norm_eps=LAYER_NORM_EPS) for _ in range(dec["depth"])])
        point, camera = cfg["point_decoder"], cfg["camera_decoder"]
        self.point_decoder = self._branch(2 * dim, point)
        self.point_head = LinearPts3d(cfg["patch_size"], point["out_dim"], 3)
        self.conf_decoder = self._branch(2 * dim, point)
        self.conf_head = LinearPts3d(cfg["patch_size"], point["out_dim"], 1)
        self.camera_decoder = self._branch(2 * dim, camera)
        self.camera_head = CameraHead(camera["out_dim"])
        self.patch_start_idx = registers
        self.gradient_checkpointing = False
        self._sites = tuple(InjectionSite(i, f"decoder.{i}", dim, i) for i in range(dec["depth"]))

    @staticmethod
    def _branch(in_dim: int, part: Mapping[str, Any]) -> TransformerDecoder:
        return TransformerDecoder(in_dim, part["dec_embed_dim"], part["depth"], part["num_heads"], part["mlp_ratio"],
                                  part["out_dim"])

    @property
    def patch_size(self) -> int:
        return self.config["patch_size"]

    def injection_sites(self) -> Tuple[InjectionSite, ...]:
        return self._sites

    def set_gradient_checkpointing(self, enabled: bool = True) -> "Pi3Backbone":
        """Recompute the encoder, decoder and branch blocks in backward to save activation memory (training)."""
        self.gradient_checkpointing = self.encoder.gradient_checkpointing = enabled
        for branch in (self.point_decoder, self.conf_decoder, self.camera_decoder):
            branch.gradient_checkpointing = enabled
        return self

    def _tables(self, grid: Tuple[int, int], head_dim: int, dtype: torch.dtype, device: torch.device) -> Tables:
        """RoPE tables ``[1, 1, R + h*w, head_dim / 2]`` of one view (registers at (0, 0), patches shifted by 1)."""
        positions = patch_positions(1, grid[0], grid[1], self.patch_start_idx, device)
        return self.rope.tables(positions, max(grid), head_dim, dtype)

    def _run_block(self, block: nn.Module, tokens: torch.Tensor, tables: Tables) -> torch.Tensor:
        if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
            return torch.utils.checkpoint.checkpoint(block, tokens, tables, use_reentrant=False)
        return block(tokens, tables)

    def decode(self, patch_tokens: torch.Tensor, views: int, grid: Tuple[int, int], encoded: List[Any],
               intermediates: Optional[Dict[str, torch.Tensor]] = None) -> torch.Tensor:
        """Encoder ``patch_tokens [B*N, h*w, C]`` -> the branches' input ``[B*N, R + h*w, 2C]`` (last two blocks)."""
        frames, _, dim = patch_tokens.shape
        registers = self.register_token.expand(frames, 1, -1, -1).flatten(0, 1)
        tokens = torch.cat((registers.to(patch_tokens.dtype), patch_tokens), dim=1)
        per_view = tokens.shape[1]
        head_dim = dim // self.config["decoder"]["num_heads"]
        frame_tables = self._tables(grid, head_dim, tokens.dtype, tokens.device)
        global_tables = tuple(table.repeat(1, 1, views, 1) for table in frame_tables)
        kept = []
        depth = len(self.decoder)
        for index, block in enumerate(self.decoder):
            if index % 2 == 0:
                tokens = self._run_block(block, tokens.reshape(frames, per_view, dim), frame_tables)
            else:
                tokens = self._run_block(block, tokens.reshape(frames // views, views * per_view, dim), global_tables)
            tokens = tokens.reshape(frames, per_view, dim)
            if self._injector_names:
                patches = self.inject(self._sites[index], tokens[:, self.patch_start_idx:], encoded, 0)
                tokens = torch.cat((tokens[:, :self.patch_start_idx], patches), dim=1)
            if intermediates is not None:
                intermediates[f"decoder.{index}"] = tokens
            if index >= depth - 2:
                kept.append(tokens)
        return torch.cat(kept, dim=-1)

    def _branches(self, hidden: torch.Tensor, grid: Tuple[int, int], shape: Tuple[int, ...],
                  intermediates: Optional[Dict[str, torch.Tensor]]) -> Dict[str, torch.Tensor]:
        """The three branches on the decoder output, as the official dict (``shape`` = ``(B, N, H, W)``)."""
        batch, views, height, width = shape
        outs = {}
        for name in ("point_decoder", "conf_decoder", "camera_decoder"):
            branch = getattr(self, name)
            outs[name] = branch(hidden, self._tables(grid, branch.head_dim, hidden.dtype, hidden.device))
            if intermediates is not None:
                intermediates[f"{name}.out"] = outs[name]
        start = self.patch_start_idx
        with _autocast_off(hidden.device):
            dtype = torch.promote_types(hidden.dtype, torch.float32)
            raw = self.point_head(outs["point_decoder"][:, start:].to(dtype), grid)
            xy, z = raw.split((2, 1), dim=-1)
            depth = z.exp()
            local_points = torch.cat((xy * depth, depth), dim=-1).reshape(batch, views, height, width, 3)
            conf = self.conf_head(outs["conf_decoder"][:, start:].to(dtype), grid)
            poses = self.camera_head(outs["camera_decoder"][:, start:].to(dtype), intermediates)
            poses = poses.reshape(batch, views, 4, 4)
            points = torch.einsum("bnij,bnhwj->bnhwi", poses[..., :3, :3], local_points) + poses[:, :, None, None,
                                                                                                 :3, 3]
        if intermediates is not None:
            intermediates["point_head.out"] = raw
        return {"points": points, "local_points": local_points,
                "conf": conf.reshape(batch, views, height, width, 1), "camera_poses": poses}

    def forward_official(self, images: torch.Tensor,
                         intermediates: Optional[Dict[str, torch.Tensor]] = None) -> Dict[str, torch.Tensor]:
        """The official ``Pi3.forward`` dict: ``points`` (official world), ``local_points`` ``[B, N, H, W, 3]``,
        ``conf`` logits ``[B, N, H, W, 1]``, ``camera_poses`` camera-to-world ``[B, N, 4, 4]``.

        Args:
            images: ``[B, N, 3, H, W]`` RGB in [0, 1], sides multiples of the patch size.
            intermediates: if a dict is given, it receives ``encoder.*``, ``decoder.{i}``, ``decoder_out.hidden``,
                ``{point,conf,camera}_decoder.out``, ``point_head.out`` and ``camera_head.fc_{t,rot}``.
        """
        dims = check_images(images, "images", patch_size=self.patch_size)
        batch, views, height, width = dims["B"], dims["S"], dims["H"], dims["W"]
        flat = images.flatten(0, 1)
        encoded = self.encode_for_injection(flat)
        normalised = (flat - self.image_mean.to(flat.dtype)) / self.image_std.to(flat.dtype)
        features = self.encoder.forward_features(normalised)
        if intermediates is not None:
            intermediates.update({f"encoder.{key}": value for key, value in features.items() if key != "x_prenorm"})
        grid = self.token_grid(height, width)
        hidden = self.decode(features["x_norm_patchtokens"], views, grid, encoded, intermediates)
        if intermediates is not None:
            intermediates["decoder_out.hidden"] = hidden
        return self._branches(hidden, grid, (batch, views, height, width), intermediates)

    def forward(self, images: torch.Tensor) -> GeometryOutput:
        """``images [B, N, 3, H, W]`` in [0, 1] -> :class:`GeometryOutput` in view 0's frame (module docstring)."""
        official = self.forward_official(images)
        world_from_cam, points = relative_to_first_view(official["camera_poses"], official["local_points"])
        logit = official["conf"]
        return GeometryOutput(points=points, conf=1 + logit[..., 0].exp(), depth=official["local_points"][..., 2],
                              world_from_cam=world_from_cam,
                              extras={"local_points": official["local_points"],
                                      "camera_poses": official["camera_poses"], "conf_logit": logit})
