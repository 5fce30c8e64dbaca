"""``CrossViewCompletion``: CroCo's pretext task, the first stage of DUSt3R's training.

Most patches of the first view are hidden; the model must fill them in from the second view, which it sees whole.
Solving it needs the decoder's cross-attention to find where each hidden patch lies in the other view, the
matching that the 3D regression later turns into relative pose. A model trained from random weights with the
regression alone can learn monocular depth for each view and not the motion between them; this task forces the
matching first.

Differences from CroCo, which drops the hidden patches from the encoder (MAE style): here they are painted grey
before the encoder (SimMIM style), so any pair backbone with ``decode_pair`` and no position tricks can run it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import torch
from torch import nn

from geoadapt.checks import check_choice, check_images, check_in_range, check_shape
from geoadapt.registry import LOSSES

from .common import Terms

__all__ = ["CompletionConfig", "CrossViewCompletion", "random_patch_mask", "patchify", "hide_patches",
           "completion_loss"]


@dataclass
class CompletionConfig:
    """Attributes:
        mask_ratio: share of the first view's patches hidden (CroCo: 0.9).
        decoder_dim: width of the model's decoder tokens (``dec_embed_dim``); checked against the model.
        patch_size: the model's patch size; checked against the model.
        normalise_targets: targets normalised per patch to zero mean and unit variance (CroCo's ``norm_pix_loss``).
    """

    mask_ratio: float = 0.9
    decoder_dim: int = 128
    patch_size: int = 16
    normalise_targets: bool = True

    def __post_init__(self) -> None:
        check_in_range(self.mask_ratio, "CompletionConfig.mask_ratio", 0.0, 1.0)
        check_in_range(self.decoder_dim, "CompletionConfig.decoder_dim", 1)
        check_in_range(self.patch_size, "CompletionConfig.patch_size", 1)


def random_patch_mask(batch: int, num_patches: int, ratio: float,
                      generator: Optional[torch.Generator] = None, device: Optional[torch.device] = None) -> torch.Tensor:
    """``[B, N]`` bool, True where a patch is hidden: exactly ``round(ratio * N)`` per row, at least one kept."""
    hidden = min(int(round(ratio * num_patches)), num_patches - 1)
    order = torch.rand(batch, num_patches, generator=generator).argsort(dim=1)
    return (order < hidden).to(device)


def patchify(images: torch.Tensor, patch_size: int) -> torch.Tensor:
    """``images [B, 3, H, W]`` -> ``[B, N, p*p*3]``, patches in row-major order (the token order), pixels (y, x, c)."""
    batch, channels, height, width = images.shape
    p = patch_size
    if height % p or width % p:
        raise ValueError(f"images of {height}x{width} px do not split into {p}x{p} patches")
    patches = images.reshape(batch, channels, height // p, p, width // p, p)
    return patches.permute(0, 2, 4, 3, 5, 1).reshape(batch, (height // p) * (width // p), p * p * channels)


def hide_patches(images: torch.Tensor, mask: torch.Tensor, patch_size: int, fill: float = 0.5) -> torch.Tensor:
    """``images [B, 3, H, W]`` in [0, 1] with the patches where ``mask [B, N]`` is set painted ``fill`` (grey:
    0 after DUSt3R's input normalisation)."""
    batch, _, height, width = images.shape
    grid = (height // patch_size, width // patch_size)
    check_shape(mask, "mask", f"{batch} {grid[0] * grid[1]}")
    pixel_mask = mask.reshape(batch, 1, *grid).repeat_interleave(patch_size, 2).repeat_interleave(patch_size, 3)
    return torch.where(pixel_mask, torch.full_like(images, fill), images)


def completion_loss(predicted: torch.Tensor, images: torch.Tensor, mask: torch.Tensor, patch_size: int,
                    normalise_targets: bool = True) -> Tuple[torch.Tensor, Terms]:
    """Mean squared error on the hidden patches.

    Args:
        predicted: ``[B, N, p*p*3]`` the pixels predicted for every patch (in ``patchify`` order).
        images: ``[B, 3, H, W]`` the whole first view, in [0, 1].
        mask: ``[B, N]`` bool, True on the hidden patches (the only ones scored).

    Returns:
        ``(loss, {"completion_mse": ..., "hidden_share": ...})``.
    """
    target = patchify(images, patch_size)
    check_shape(predicted, "predicted", " ".join(str(n) for n in target.shape))
    if normalise_targets:
        mean, var = target.mean(-1, keepdim=True), target.var(-1, keepdim=True)
        target = (target - mean) / (var + 1e-6).sqrt()
    per_patch = (predicted.float() - target).pow(2).mean(-1)
    loss = per_patch[mask].mean() if mask.any() else per_patch.sum() * 0.0
    return loss, {"completion_mse": loss.detach(), "hidden_share": mask.float().mean().detach()}


@LOSSES.register("cross_view_completion")
class CrossViewCompletion(nn.Module):
    """CroCo pretraining on pairs: hide most patches of view 1, predict their pixels from the decoder's view-1 tokens.

    The batch needs ``images [B, 2, 3, H, W]`` (any pair data set, no ground truth). The model must have
    ``decode_pair`` (the DUSt3R pair backbones). The pixel head belongs to this objective, not to the model: it is
    thrown away after pretraining, as CroCo's is. One phase, ``"main"``: the model's trainable parameters and the head.
    """

    phases = ("main",)

    def __init__(self, config: Optional[CompletionConfig] = None, **options: Any) -> None:
        super().__init__()
        if config is not None and options:
            raise TypeError("give either a CompletionConfig or its fields as keyword arguments, not both")
        self.config = config if config is not None else CompletionConfig(**options)
        self.pixel_head = nn.Linear(self.config.decoder_dim, self.config.patch_size ** 2 * 3)

    def parameter_groups(self, model: nn.Module) -> Dict[str, List[nn.Parameter]]:
        return {"main": [p for p in model.parameters() if p.requires_grad] + list(self.pixel_head.parameters())}

    def _check_model(self, model: nn.Module) -> None:
        if not callable(getattr(model, "decode_pair", None)):
            raise TypeError(f"cross_view_completion needs a pair backbone with decode_pair() (DUSt3R); "
                            f"got {type(model).__name__}")
        if model.patch_size != self.config.patch_size:
            raise ValueError(f"objective.patch_size is {self.config.patch_size} but the model's patch size is "
                             f"{model.patch_size}")

    def forward(self, batch: Dict[str, Any], model: nn.Module, phase: str = "main") -> Tuple[torch.Tensor, Terms]:
        check_choice(phase, "phase", self.phases)
        if "images" not in batch:
            raise KeyError(f"cross-view completion needs batch['images']; the batch has {', '.join(sorted(batch))}")
        images = batch["images"]
        check_images(images, "batch['images']", views=2)
        self._check_model(model)
        first, second = images[:, 0], images[:, 1]
        p = self.config.patch_size
        num_patches = (first.shape[-2] // p) * (first.shape[-1] // p)
        mask = random_patch_mask(first.shape[0], num_patches, self.config.mask_ratio, device=first.device)
        outputs1, _, _ = model.decode_pair(hide_patches(first, mask, p), second)
        tokens = outputs1[-1]
        if tokens.shape[-1] != self.config.decoder_dim:
            raise ValueError(f"objective.decoder_dim is {self.config.decoder_dim} but the model's decoder tokens are "
                             f"{tokens.shape[-1]} wide")
        loss, terms = completion_loss(self.pixel_head(tokens), first, mask, p, self.config.normalise_targets)
        return loss, {**terms, "total": loss.detach()}
