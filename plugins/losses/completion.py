"""The loss of CroCo's pretext task (cross-view completion), the first stage of DUSt3R's training, and its masking.

Most patches of the first view are hidden; the model must fill them in from the second view, which it sees whole.
Solving it needs the decoder's cross-attention to find where each hidden patch lies in the other view, the
matching that the 3D regression later turns into relative pose. A model trained from random weights with the
regression alone can learn monocular depth for each view and not the motion between them; this task forces the
matching first.

Differences from CroCo, which drops the hidden patches from the encoder (MAE style): here they are painted grey
before the encoder (SimMIM style), so any pair backbone with ``decode_pair`` and no position tricks can run it.
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch

from geoadapt.checks import check_shape

from .common import Terms

__all__ = ["random_patch_mask", "patchify", "hide_patches", "completion_loss"]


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
