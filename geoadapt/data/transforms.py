"""Resizing, cropping, flipping and relighting of snippet samples that keep K, depth and poses consistent.

All functions take and return a sample dict (``images [T, 3, H, W]``, ``K [T, 3, 3]``, optional ``depth
[T, H, W]`` and ``world_from_cam [T, 4, 4]``; other keys pass through) and never modify their input.

Convention (geoadapt.conventions): pixel (u, v) = (column, row) on the integer grid, so resampling by ``scale``
maps ``u -> (u + 0.5) * scale - 0.5`` (pixel centres stay centres, as OpenCV and torch resample), a crop at
``left`` maps ``u -> u - left`` and a horizontal flip maps ``u -> W - 1 - u``.
"""

from __future__ import annotations

from typing import Dict, Optional, Tuple, Union

import torch
import torch.nn.functional as F

from ..checks import check_multiple_of

__all__ = ["resize_snippet", "crop_snippet", "hflip_snippet", "relight_snippet", "fitted_size", "fit_snippet",
           "MIRROR_X"]

Sample = Dict[str, object]

MIRROR_X = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=torch.float64))
"""The reflection x -> -x; a flipped snippet's poses are ``MIRROR_X @ world_from_cam @ MIRROR_X``."""


def resize_snippet(sample: Sample, height: int, width: int) -> Sample:
    """Resample to ``height x width`` (images: area/bilinear with antialiasing; depth: nearest). K follows."""
    images = sample["images"]
    old_h, old_w = images.shape[-2:]
    if (old_h, old_w) == (height, width):
        return dict(sample)
    out = dict(sample)
    out["images"] = F.interpolate(images, size=(height, width), mode="bilinear", align_corners=False,
                                  antialias=height < old_h or width < old_w).clamp(0.0, 1.0)
    if "depth" in sample:
        # Nearest keeps depth values real (no mixing across occlusion edges); "nearest-exact" is centre-aligned.
        out["depth"] = F.interpolate(sample["depth"][:, None], size=(height, width), mode="nearest-exact")[:, 0]
    scale_x, scale_y = width / old_w, height / old_h
    K = sample["K"].clone()
    K[:, 0, 0] *= scale_x
    K[:, 0, 1] *= scale_x
    K[:, 1, 1] *= scale_y
    K[:, 0, 2] = (K[:, 0, 2] + 0.5) * scale_x - 0.5
    K[:, 1, 2] = (K[:, 1, 2] + 0.5) * scale_y - 0.5
    out["K"] = K
    return out


def crop_snippet(sample: Sample, top: int, left: int, height: int, width: int) -> Sample:
    """Crop rows ``top:top+height`` and columns ``left:left+width``; the principal point shifts."""
    images = sample["images"]
    full_h, full_w = images.shape[-2:]
    if top < 0 or left < 0 or top + height > full_h or left + width > full_w or height <= 0 or width <= 0:
        raise ValueError(f"crop (top={top}, left={left}, height={height}, width={width}) does not fit in an image "
                         f"of {full_h}x{full_w}")
    out = dict(sample)
    out["images"] = images[..., top:top + height, left:left + width]
    if "depth" in sample:
        out["depth"] = sample["depth"][..., top:top + height, left:left + width]
    K = sample["K"].clone()
    K[:, 0, 2] -= left
    K[:, 1, 2] -= top
    out["K"] = K
    return out


def hflip_snippet(sample: Sample) -> Sample:
    """Mirror left-right. K's cx becomes ``W - 1 - cx`` and every pose is conjugated by the x-reflection.

    The mirrored frames are exactly what a mirrored camera would see in a mirrored world: points in camera
    frames flip x, ``world_from_cam -> M world_from_cam M`` with ``M = diag(-1, 1, 1, 1)``, so relative poses
    and depth stay consistent with the flipped images (depth itself only flips).
    """
    width = sample["images"].shape[-1]
    out = dict(sample)
    out["images"] = sample["images"].flip(-1)
    if "depth" in sample:
        out["depth"] = sample["depth"].flip(-1)
    K = sample["K"].clone()
    K[:, 0, 2] = width - 1 - K[:, 0, 2]
    K[:, 0, 1] = -K[:, 0, 1]  # skew changes sign with the x axis
    out["K"] = K
    if "world_from_cam" in sample:
        pose = sample["world_from_cam"]
        mirror = MIRROR_X.to(pose)
        out["world_from_cam"] = mirror @ pose @ mirror
    return out


def relight_snippet(sample: Sample, strength: float = 1.0, generator: Optional[torch.Generator] = None) -> Sample:
    """Multiply every frame by its own smooth random gain field; geometry is untouched.

    Scenes lit by lamps fixed in the world tie brightness to distance, and a model trained on them alone learns that
    tie, which a light at the camera (the colon's) turns around. The field makes brightness uninformative: a radial
    term about a random centre, brighter or darker there with equal chance, times coarse log-normal noise.

    Args:
        sample: images ``[T, 3, H, W]`` in [0, 1].
        strength: scales the log gain; at 1 the radial term reaches a factor of up to ``e`` and the noise's standard
            deviation is 0.3 in log gain. 0 leaves the images as they are.
        generator: the random source (torch's global one if None).

    Returns:
        The sample with images ``[T, 3, H, W]`` relit and clipped to [0, 1].
    """
    images = sample["images"]
    frames, _, height, width = images.shape
    draw = lambda *shape: torch.rand(*shape, generator=generator)  # noqa: E731
    rows = torch.linspace(-1.0, 1.0, height).view(1, height, 1)
    cols = torch.linspace(-1.0, 1.0, width).view(1, 1, width)
    centre = draw(frames, 2) - 0.5                            # within the middle half of the image
    radius = ((rows - centre[:, :1, None]).square() + (cols - centre[:, 1:, None]).square()) / 2.0
    amplitude = 2.0 * draw(frames, 1, 1) - 1.0                # its sign: bright or dark at the centre
    noise = torch.randn(frames, 1, 3, 3, generator=generator) * 0.3
    coarse = F.interpolate(noise, size=(height, width), mode="bicubic", align_corners=True)[:, 0]
    log_gain = strength * (amplitude * (1.0 - 2.0 * radius.clamp(max=1.0)) + coarse)
    out = dict(sample)
    out["images"] = (images * log_gain.exp()[:, None].to(images.dtype)).clamp(0.0, 1.0)
    return out


def fitted_size(frame_size: Tuple[int, int], size: Union[None, int, Tuple[int, int]] = None, *,
                patch_size: Optional[int] = None) -> Tuple[int, int]:
    """The ``(h, w)`` that :func:`fit_snippet` brings frames of ``frame_size`` to (the same arithmetic).

    Args:
        frame_size: ``(H, W)`` of the frames.
        size: None (keep), an int (the longer side becomes ``size``, aspect kept, sides rounded) or ``(H, W)``.
        patch_size: then both sides are floored to multiples of it (ViT patch size).

    Raises:
        ValueError: a side shorter than ``patch_size`` (nothing would be left after cropping).
    """
    height, width = (int(side) for side in frame_size)
    if isinstance(size, int):
        scale = size / max(height, width)
        height, width = max(1, round(height * scale)), max(1, round(width * scale))
    elif size is not None:
        height, width = (int(side) for side in size)
    if patch_size is not None:
        crop_h, crop_w = height // patch_size * patch_size, width // patch_size * patch_size
        check_multiple_of(crop_h, patch_size, f"image height after resizing ({height}) cropped to the patch size")
        check_multiple_of(crop_w, patch_size, f"image width after resizing ({width}) cropped to the patch size")
        height, width = crop_h, crop_w
    return height, width


def fit_snippet(sample: Sample, size: Union[None, int, Tuple[int, int]] = None, *, keep_aspect: bool = True,
                patch_size: Optional[int] = None) -> Sample:
    """Bring a snippet to the size a model wants (:func:`fitted_size` of its frames' size), keeping K consistent.

    Args:
        size: None (keep), an int (the longer side becomes ``size``, aspect kept) or ``(H, W)`` (exactly that:
            scaled to cover it and centre-cropped when ``keep_aspect``, squashed otherwise).
        keep_aspect: never change the aspect ratio of pixels (the default); False squashes to ``(H, W)``.
        patch_size: afterwards centre-crop both sides down to multiples of it (ViT patch size).
    """
    height, width = sample["images"].shape[-2:]
    if size is not None:
        target_h, target_w = fitted_size((height, width), size)
        if keep_aspect and not isinstance(size, int):
            scale = max(target_h / height, target_w / width)
            sample = resize_snippet(sample, max(target_h, round(height * scale)), max(target_w, round(width * scale)))
            new_h, new_w = sample["images"].shape[-2:]
            sample = crop_snippet(sample, (new_h - target_h) // 2, (new_w - target_w) // 2, target_h, target_w)
        else:
            sample = resize_snippet(sample, target_h, target_w)
    if patch_size is not None:
        new_h, new_w = sample["images"].shape[-2:]
        crop_h, crop_w = fitted_size((new_h, new_w), patch_size=patch_size)
        sample = crop_snippet(sample, (new_h - crop_h) // 2, (new_w - crop_w) // 2, crop_h, crop_w)
    return sample
