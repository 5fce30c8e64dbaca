"""The VGGT Aggregator: per-frame tokens from the patch embed, then alternating frame / global attention.

Each frame's tokens are ``[camera (1), register (R), patches (h*w)]`` (``patch_start_idx = 1 + R``). Camera and
register tokens come in two slots: slot 0 for frame 0 (the reference frame), slot 1 for every other frame.
Frame blocks attend within a frame (``[B*S, P, C]``), global blocks across all frames of a sample
(``[B, S*P, C]``). Layer ``i``'s output is frame block ``i``'s and global block ``i``'s outputs concatenated on
channels, ``[B, S, P, 2C]``.

Injection (adapters): :meth:`Aggregator.forward` takes ``inject(kind, index, patch_tokens) -> patch_tokens``,
called after the blocks whose kind is in ``inject_after``. It is the one place that knows the token layout: the
callable receives patch tokens only, ``[B*S, h*w, C]`` row-major, in the frame order of ``images.flatten(0, 1)``;
the special tokens are stripped before and put back after, and global-block tokens are viewed per frame.
"""

from __future__ import annotations

from typing import Callable, Dict, List, Optional, Sequence, Tuple

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from .attention import Block
from .config import VGGTConfig
from .patch_embed import DinoViT, build_patch_embed
from .rope import RotaryEmbedding2D, patch_positions

__all__ = ["Aggregator", "IMAGENET_MEAN", "IMAGENET_STD", "Injector"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

Injector = Callable[[str, int, torch.Tensor], torch.Tensor]


def _per_frame_slots(token: torch.Tensor, batch: int, frames: int) -> torch.Tensor:
    """``[1, 2, X, C] -> [B*S, X, C]``: slot 0 for frame 0, slot 1 for frames 1..S-1."""
    first = token[:, :1].expand(batch, 1, *token.shape[2:])
    others = token[:, 1:].expand(batch, frames - 1, *token.shape[2:])
    return torch.cat([first, others], dim=1).reshape(batch * frames, *token.shape[2:])


class Aggregator(nn.Module):
    """Alternating-attention aggregator (official key names ``aggregator.*``).

    Args:
        config: the model's :class:`~geoadapt.backbones.vggt.config.VGGTConfig`.
    """

    def __init__(self, config: VGGTConfig) -> None:
        super().__init__()
        settings = config.aggregator
        embed_dim, patch_size = config.embed_dim, config.patch_size
        self.patch_size = patch_size
        self.embed_dim = embed_dim
        self.depth = settings.depth
        self.aa_order = list(settings.aa_order)
        self.aa_block_size = settings.aa_block_size
        self.head_dim = embed_dim // settings.num_heads
        self.patch_embed = build_patch_embed(config.patch_embed, config.img_size, patch_size)
        self.rope = RotaryEmbedding2D(settings.rope_freq) if settings.rope_freq > 0 else None

        def make_block() -> Block:
            return Block(embed_dim, settings.num_heads, settings.mlp_ratio, qkv_bias=settings.qkv_bias,
                         proj_bias=settings.proj_bias, ffn_bias=settings.ffn_bias,
                         init_values=settings.init_values, qk_norm=settings.qk_norm,
                         rope=self.rope is not None)

        self.frame_blocks = nn.ModuleList([make_block() for _ in range(self.depth)])
        self.global_blocks = nn.ModuleList([make_block() for _ in range(self.depth)])
        registers = settings.num_register_tokens
        self.camera_token = nn.Parameter(torch.randn(1, 2, 1, embed_dim) * 1e-6)
        self.register_token = nn.Parameter(torch.randn(1, 2, registers, embed_dim) * 1e-6)
        self.patch_start_idx = 1 + registers
        self.build_normalisation()
        self.kept_layers = sorted(set(settings.cached_layer_indices) | {self.depth - 1})
        self.gradient_checkpointing = False

    def build_normalisation(self, device: Optional[torch.device] = None) -> None:
        """(Re)create the ImageNet mean / std buffers; they are not in the state dict (non-persistent), so a model
        built on the meta device gets them here after its weights are assigned."""
        self.register_buffer("_resnet_mean", torch.tensor(IMAGENET_MEAN, device=device).view(1, 1, 3, 1, 1),
                             persistent=False)
        self.register_buffer("_resnet_std", torch.tensor(IMAGENET_STD, device=device).view(1, 1, 3, 1, 1),
                             persistent=False)

    def schedule(self) -> List[Tuple[str, int]]:
        """The blocks in forward order as ``(kind, index)``, kind ``"frame"`` or ``"global"``."""
        order = []
        for group in range(self.depth // self.aa_block_size):
            for kind in self.aa_order:
                order.extend((kind, group * self.aa_block_size + j) for j in range(self.aa_block_size))
        return order

    def normalise(self, images: torch.Tensor) -> torch.Tensor:
        """``[B, S, 3, H, W]`` in [0, 1] -> ImageNet-normalised."""
        return (images - self._resnet_mean) / self._resnet_std

    def _run_block(self, block: Block, tokens: torch.Tensor, tables: Optional[Tuple[torch.Tensor, ...]]):
        if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
            return checkpoint(block, tokens, tables, use_reentrant=False)
        return block(tokens, tables)

    def _inject(self, inject: Injector, kind: str, index: int, tokens: torch.Tensor, frames: int) -> torch.Tensor:
        """Apply ``inject`` to the patch tokens of ``tokens`` (frame ``[B*S, P, C]`` or global ``[B, S*P, C]``)."""
        shape = tokens.shape
        per_frame = tokens.reshape(-1, shape[1] // frames if kind == "global" else shape[1], shape[-1])
        special, patches = per_frame[:, :self.patch_start_idx], per_frame[:, self.patch_start_idx:]
        patches = inject(kind, index, patches)
        return torch.cat([special, patches], dim=1).reshape(shape)

    def forward(self, images: torch.Tensor, inject: Optional[Injector] = None,
                inject_after: Sequence[str] = ("global",), keep_layers: Sequence[int] = (),
                intermediates: Optional[Dict[str, torch.Tensor]] = None) -> Tuple[List[Optional[torch.Tensor]], int]:
        """Run the aggregator.

        Args:
            images: ``[B, S, 3, H, W]`` in [0, 1] (H, W multiples of the patch size).
            inject: the injection callable (see the module docstring), or None.
            inject_after: block kinds after which ``inject`` is called.
            keep_layers: layer indices to return besides ``cached_layer_indices`` and the last layer.
            intermediates: if a dict is given, the patch-embed outputs and normalised images are stored in it.

        Returns:
            ``(layers, patch_start_idx)``: ``depth`` entries ``[B, S, P, 2C]`` (None for layers not kept).
        """
        batch, frames, _, height, width = images.shape
        normalised = self.normalise(images).reshape(batch * frames, 3, height, width)
        if isinstance(self.patch_embed, DinoViT):
            features = self.patch_embed.forward_features(normalised)
            patch_tokens = features["x_norm_patchtokens"]
        else:
            features = {}
            patch_tokens = self.patch_embed(normalised)
        if intermediates is not None:
            intermediates["normalized_images"] = normalised  # the official code's name, as the golden cases record it
            intermediates.update({f"patch_embed.{k}": v for k, v in features.items() if k != "x_prenorm"})
        tokens = torch.cat([_per_frame_slots(self.camera_token, batch, frames),
                            _per_frame_slots(self.register_token, batch, frames), patch_tokens], dim=1)
        per_frame_tokens, dim = tokens.shape[1], tokens.shape[2]
        frame_tables = global_tables = None
        if self.rope is not None:
            # Every frame has the same positions: one frame's tables broadcast over B*S (frame blocks) and repeat
            # S times along the sequence (global blocks). Positions are shifted by 1 (camera token leads), so the
            # largest is max(h, w).
            grid_h, grid_w = height // self.patch_size, width // self.patch_size
            positions = patch_positions(1, grid_h, grid_w, self.patch_start_idx, images.device)
            frame_tables = self.rope.tables(positions, max(grid_h, grid_w), self.head_dim, torch.float32)
            global_tables = tuple(t.repeat(1, 1, frames, 1) for t in frame_tables)
        keep = set(self.kept_layers) | {k % self.depth for k in keep_layers}
        outputs: Dict[str, Dict[int, torch.Tensor]] = {"frame": {}, "global": {}}
        for kind, index in self.schedule():
            if kind == "frame":
                tokens = tokens.reshape(batch * frames, per_frame_tokens, dim)
                tokens = self._run_block(self.frame_blocks[index], tokens, frame_tables)
            else:
                tokens = tokens.reshape(batch, frames * per_frame_tokens, dim)
                tokens = self._run_block(self.global_blocks[index], tokens, global_tables)
            if inject is not None and kind in inject_after:
                tokens = self._inject(inject, kind, index, tokens, frames)
            if index in keep:
                outputs[kind][index] = tokens.reshape(batch, frames, per_frame_tokens, dim)
        layers = [torch.cat([outputs["frame"][i], outputs["global"][i]], dim=-1) if i in keep else None
                  for i in range(self.depth)]
        return layers, self.patch_start_idx
