"""A third backbone family in geoadapt: a small joint-attention pair ViT (both views' tokens attend together),
registered, adapted with LoRA + DRM and trained with the supervised objective. See docs/adapting-a-new-model.md."""

from typing import Tuple

import torch
from timm.models.vision_transformer import Block
from torch import nn

import geoadapt
from geoadapt.backbone import GeometryBackbone, InjectionSite
from geoadapt.checks import check_images
from geoadapt.output import GeometryOutput
from geoadapt.registry import BACKBONES


class JointPairViT(GeometryBackbone):
    """Patch embed -> view embedding -> ``depth`` joint blocks over both views -> linear head (x, y, z, conf)."""

    family = "joint_pair_vit"

    def __init__(self, dim: int = 96, depth: int = 4, heads: int = 3, patch: int = 16) -> None:
        super().__init__()
        self.config = {"dim": dim, "depth": depth, "heads": heads, "patch": patch}
        self.patch_embed = nn.Conv2d(3, dim, patch, stride=patch)
        self.view_embed = nn.Parameter(torch.zeros(2, 1, dim))  # tells the views apart
        self.blocks = nn.ModuleList([Block(dim, heads) for _ in range(depth)])  # attn.qkv / attn.proj: LoRA targets
        self.norm = nn.LayerNorm(dim)
        self.head = nn.Linear(dim, 4 * patch * patch)

    @property
    def patch_size(self) -> int:
        return self.config["patch"]

    def injection_sites(self) -> Tuple[InjectionSite, ...]:
        return tuple(InjectionSite(i, f"blocks.{i}", self.config["dim"], i) for i in range(self.config["depth"]))

    def forward(self, images: torch.Tensor) -> GeometryOutput:
        dims = check_images(images, "images", views=2)
        (batch, height, width), patch = (dims["B"], dims["H"], dims["W"]), self.patch_size
        h, w = self.token_grid(height, width)
        frames = images.flatten(0, 1)                                             # [B*2, 3, H, W]
        tokens = self.patch_embed(frames * 2 - 1).flatten(2).transpose(1, 2)      # [B*2, h*w, C]
        tokens = tokens + self.view_embed.repeat(batch, 1, 1)
        streams = [self.encode_for_injection(images[:, view]) for view in (0, 1)]  # one stream per view
        for site, block in zip(self.injection_sites(), self.blocks):
            joint = block(tokens.reshape(batch, 2 * h * w, -1))                   # both views attend together
            views = joint.view(batch, 2, h * w, -1)
            views = [self.inject(site, views[:, v], streams[v], v) for v in (0, 1)]
            tokens = torch.stack(views, 1).flatten(0, 1)
        maps = self.head(self.norm(tokens)).view(batch, 2, h, w, patch, patch, 4)
        maps = maps.permute(0, 1, 2, 4, 3, 5, 6).reshape(batch, 2, h * patch, w * patch, 4)
        xy, z = maps[..., :2], maps[..., 2:3].exp()                               # positive depth
        return GeometryOutput(points=torch.cat([xy * z, z], -1), conf=1 + maps[..., 3].exp())


@BACKBONES.register("joint_pair_vit_small")
def joint_pair_vit_small(pretrained=None, **config) -> JointPairViT:
    model = JointPairViT(**config)
    if pretrained is not None:
        from geoadapt.weights import load_strict, read_checkpoint

        state_dict, _, path = read_checkpoint(pretrained)
        load_strict(model, state_dict, source=str(path))
    return model


if __name__ == "__main__":
    torch.manual_seed(0)
    model = geoadapt.create_backbone("joint_pair_vit_small")
    geoadapt.attach_lora(model, rank=4, targets=r"blocks\.\d+\.attn\.(qkv|proj)")
    geoadapt.attach_drm(model, layers=2, encoder="resnet18")
    images = torch.rand(1, 2, 3, 128, 128)
    print(model(images).points.shape)                                            # [1, 2, 128, 128, 3]
