"""Bringing frames of any size to a model's input size without squashing them, and mapping results back.

A frame ``H x W`` is scaled uniformly, then centre-cropped (``"crop"``: the frame covers the target) or padded
with black (``"pad"``: the whole frame is kept) to ``height x width``. :class:`Framing` records the scale and the
offset so that intrinsics follow (``adjust_intrinsics``) and dense predictions return to the frame's own pixel
grid (``to_source``), with the pixels the model never saw marked invalid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import torch
import torch.nn.functional as F

from ..checks import check_choice, check_shape

__all__ = ["FRAMING_MODES", "Framing", "plan_framing", "fit_images"]

FRAMING_MODES = ("crop", "pad")


@dataclass(frozen=True)
class Framing:
    """How a ``source`` frame maps to the ``target`` input: ``target_pixel = scale * source_pixel + offset``.

    Attributes:
        source: ``(H, W)`` of the frame.
        target: ``(h, w)`` of the model input.
        scale: uniform scale factor (the same for both axes: nothing is squashed).
        offset: ``(du, dv)`` in target pixels; negative when cropping, positive when padding.
    """

    source: Tuple[int, int]
    target: Tuple[int, int]
    scale: float
    offset: Tuple[float, float]

    @property
    def scaled_size(self) -> Tuple[int, int]:
        """``(h', w')`` of the scaled frame before the crop or pad."""
        return round(self.source[0] * self.scale), round(self.source[1] * self.scale)

    def input_mask(self) -> torch.Tensor:
        """``[h, w]`` bool: the input pixels that show the frame (False on the padding)."""
        mask = torch.zeros(self.target, dtype=torch.bool)
        scaled_h, scaled_w = self.scaled_size
        du, dv = round(self.offset[0]), round(self.offset[1])
        mask[max(dv, 0):max(dv, 0) + min(scaled_h, self.target[0]), max(du, 0):max(du, 0) + min(scaled_w, self.target[1])] = True
        return mask

    def adjust_intrinsics(self, K: torch.Tensor) -> torch.Tensor:
        """``K [..., 3, 3]`` of the source frame -> the intrinsics of the model input (pixel-centre convention)."""
        check_shape(K, "K", "... 3 3")
        adjusted = K.clone()
        adjusted[..., :2, :] = K[..., :2, :] * self.scale
        # Pixel centres sit at integer coordinates: scaling about the centre of pixel (0, 0).
        adjusted[..., 0, 2] = (K[..., 0, 2] + 0.5) * self.scale - 0.5 + self.offset[0]
        adjusted[..., 1, 2] = (K[..., 1, 2] + 0.5) * self.scale - 0.5 + self.offset[1]
        return adjusted

    def intrinsics_to_source(self, K: torch.Tensor) -> torch.Tensor:
        """The inverse of :meth:`adjust_intrinsics`: ``K [..., 3, 3]`` of the model input -> of the source frame."""
        check_shape(K, "K", "... 3 3")
        source = K.clone()
        source[..., 0, 2] = (K[..., 0, 2] + 0.5 - self.offset[0]) / self.scale - 0.5
        source[..., 1, 2] = (K[..., 1, 2] + 0.5 - self.offset[1]) / self.scale - 0.5
        source[..., :2, :2] = K[..., :2, :2] / self.scale
        return source

    def to_source(self, maps: torch.Tensor, mode: str = "bilinear") -> Tuple[torch.Tensor, torch.Tensor]:
        """Map dense predictions on the input grid back to the frame's grid.

        Args:
            maps: ``[B, C, h, w]`` predictions at the model input.
            mode: interpolation mode (``"bilinear"`` or ``"nearest"``).

        Returns:
            ``(maps [B, C, H, W], valid [B, H, W])``: ``valid`` is False where the model saw no pixel (the
            borders cut off by ``"crop"``); those entries are 0.
        """
        dims = check_shape(maps, "maps", f"B C {self.target[0]} {self.target[1]}")
        scaled_h, scaled_w = self.scaled_size
        du, dv = round(self.offset[0]), round(self.offset[1])
        # Place the input into the scaled frame's grid (crop: the input is a window of it; pad: it is inside).
        canvas = maps.new_zeros(dims["B"], dims["C"], scaled_h, scaled_w)
        seen = maps.new_zeros(dims["B"], 1, scaled_h, scaled_w)
        top, left = max(dv, 0), max(du, 0)                       # in the input
        row, col = max(-dv, 0), max(-du, 0)                      # in the scaled frame
        rows = min(self.target[0] - top, scaled_h - row)
        cols = min(self.target[1] - left, scaled_w - col)
        canvas[:, :, row:row + rows, col:col + cols] = maps[:, :, top:top + rows, left:left + cols]
        seen[:, :, row:row + rows, col:col + cols] = 1
        kwargs = {"align_corners": False} if mode == "bilinear" else {}
        resized = F.interpolate(canvas, size=self.source, mode=mode, **kwargs)
        # Normalised interpolation: at the edge of the seen region, unseen zeros must not pull values down.
        weight = F.interpolate(seen, size=self.source, mode=mode, **kwargs)
        valid = weight[:, 0] > 0.5
        return torch.where(valid[:, None], resized / weight.clamp_min(1e-6), torch.zeros_like(resized)), valid


def plan_framing(source: Tuple[int, int], target: Tuple[int, int], mode: str = "crop") -> Framing:
    """The :class:`Framing` of a ``source = (H, W)`` frame into ``target = (h, w)`` by ``mode`` (crop or pad)."""
    check_choice(mode, "mode", FRAMING_MODES)
    (height, width), (target_h, target_w) = source, target
    if min(height, width, target_h, target_w) <= 0:
        raise ValueError(f"frame and target sizes must be positive, got source {source} and target {target}")
    ratios = (target_h / height, target_w / width)
    scale = max(ratios) if mode == "crop" else min(ratios)
    scaled_h, scaled_w = round(height * scale), round(width * scale)
    offset = ((target_w - scaled_w) // 2, (target_h - scaled_h) // 2)
    return Framing(source=(height, width), target=(target_h, target_w), scale=scale,
                   offset=(float(offset[0]), float(offset[1])))


def fit_images(images: torch.Tensor, target: Tuple[int, int], mode: str = "crop") -> Tuple[torch.Tensor, Framing]:
    """Scale and centre-crop or pad ``images [..., 3, H, W]`` to ``target = (h, w)`` (no squashing).

    Returns:
        ``(images [..., 3, h, w], framing)``; padding is black (0).
    """
    check_shape(images, "images", "... 3 H W")
    framing = plan_framing(tuple(images.shape[-2:]), target, mode)
    leading = images.shape[:-3]
    flat = images.reshape(-1, *images.shape[-3:])
    if framing.scaled_size != framing.source:
        flat = F.interpolate(flat, size=framing.scaled_size, mode="bilinear", align_corners=False,
                             antialias=framing.scale < 1)
    du, dv = int(framing.offset[0]), int(framing.offset[1])
    # F.pad with negative amounts crops; the same call covers both modes.
    target_h, target_w = target
    flat = F.pad(flat, (du, target_w - flat.shape[-1] - du, dv, target_h - flat.shape[-2] - dv))
    return flat.clamp(0, 1).reshape(*leading, 3, target_h, target_w), framing
