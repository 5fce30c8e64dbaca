"""A third backbone family for geoadapt: ``TinyPairViT``, a small ViT pair model (docs/extending.md).

Both views' patch tokens go through one stack of timm ViT blocks together (joint attention is the cross-view
exchange), then a linear head per view turns each token into a patch of 3D points and confidences, all in view 0's
camera frame. Injection sites: after the patch embedding (``block`` None) and after every block, so that
``geoadapt.attach_drm`` and ``geoadapt.attach_lora`` work unchanged.

Run it: ``python docs/examples/third_backbone.py``.
"""

from typing import Optional, Tuple

import torch
import torch.nn.functional as F
from timm.layers import build_sincos2d_pos_embed
from timm.models.vision_transformer import Block
from torch import nn

import geoadapt
from geoadapt.backbone_base import InjectionSite
from geoadapt.checks import check_images
from geoadapt.plugins.lora import FamilyTargets, register_lora_targets
from geoadapt.registry import BACKBONES
from geoadapt.weights import load_strict, read_checkpoint


class TinyPairViT(geoadapt.GeometryBackbone):
    """``forward(images [B, 2, 3, H, W] in [0, 1]) -> GeometryOutput`` (points of both views in view 0's frame)."""

    family = "tiny_pair_vit"

    def __init__(self, dim: int = 64, depth: int = 3, num_heads: int = 4, patch_size: int = 8) -> None:
        super().__init__()
        self.config = dict(dim=dim, depth=depth, num_heads=num_heads, patch_size=patch_size)
        self.patch_embed = nn.Conv2d(3, dim, patch_size, stride=patch_size)
        self.view_embed = nn.Parameter(torch.zeros(2, 1, dim))  # tells the shared blocks which view a token is from
        self.blocks = nn.ModuleList(Block(dim, num_heads, qkv_bias=True) for _ in range(depth))
        self.norm = nn.LayerNorm(dim)
        self.heads = nn.ModuleList(nn.Linear(dim, 4 * patch_size ** 2) for _ in range(2))  # x, y, log z, conf
        self._sites = (InjectionSite(0, "patch_embed", dim, None),) + tuple(
            InjectionSite(i + 1, f"blocks.{i}", dim, i) for i in range(depth))

    @property
    def patch_size(self) -> int:
        return self.config["patch_size"]

    def injection_sites(self) -> Tuple[InjectionSite, ...]:
        return self._sites

    def forward(self, images: torch.Tensor) -> geoadapt.GeometryOutput:
        dims = check_images(images, views=2, patch_size=self.patch_size)
        grid = self.token_grid(dims["H"], dims["W"])
        views = images.unbind(1)  # each view is one image stream: adapters see its own images and tokens
        streams = [self.encode_for_injection(view) for view in views]
        position = build_sincos2d_pos_embed(list(grid), self.config["dim"], device=images.device)
        tokens = [self.patch_embed(view * 2 - 1).flatten(2).transpose(1, 2) + position for view in views]
        tokens = [self.inject(self._sites[0], x, streams[s], s) for s, x in enumerate(tokens)]
        count = grid[0] * grid[1]
        for index, block in enumerate(self.blocks):
            joint = block(torch.cat([x + self.view_embed[s] for s, x in enumerate(tokens)], dim=1))
            tokens = [self.inject(self._sites[index + 1], x, streams[s], s)
                      for s, x in enumerate(joint.split(count, dim=1))]
        maps = [self._head(head, self.norm(x), grid) for head, x in zip(self.heads, tokens)]
        points, conf = zip(*maps)
        return geoadapt.GeometryOutput(points=torch.stack(points, 1), conf=torch.stack(conf, 1))

    def _head(self, head: nn.Linear, tokens: torch.Tensor, grid: Tuple[int, int]):
        """``tokens [N, h*w, C] -> (points [N, H, W, 3], conf [N, H, W])``: each token predicts its own patch."""
        patches = head(tokens).transpose(1, 2).reshape(tokens.shape[0], -1, *grid)
        x, y, log_z, conf = F.pixel_shuffle(patches, self.patch_size).permute(0, 2, 3, 1).unbind(-1)
        z = log_z.exp()  # positive depth
        return torch.stack([x * z, y * z, z], dim=-1), 1 + conf.exp()  # conf >= 1, as DUSt3R's


@BACKBONES.register("tiny_pair_vit")
def tiny_pair_vit(pretrained: Optional[str] = None, **config) -> TinyPairViT:
    """The registry's factory: ``geoadapt.create_backbone("tiny_pair_vit", pretrained=None, dim=..., ...)``."""
    model = TinyPairViT(**config)
    if pretrained is not None:
        state_dict, _, path = read_checkpoint(pretrained)
        load_strict(model, state_dict, source=str(path))
    return model


# Optional: named LoRA presets, so attach_lora(model) and attach_lora(model, layers=N) work for this family too.
register_lora_targets("tiny_pair_vit", FamilyTargets(stacks=("blocks",),
                                                     presets={"colonadapter": ("attn.qkv", "attn.proj")}))


if __name__ == "__main__":
    model = geoadapt.create_backbone("tiny_pair_vit")
    geoadapt.attach_lora(model, targets=["attn.qkv", "attn.proj"])
    geoadapt.attach_drm(model, layers=2)
    forward, reverse = model.forward_both_orders(torch.rand(1, 2, 3, 64, 96))
    print("points", tuple(forward.points.shape), "conf", tuple(forward.conf.shape))
    print("trainable:", sum(p.numel() for p in model.parameters() if p.requires_grad), "adapter parameters")
