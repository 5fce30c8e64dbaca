"""Focal length of a camera-frame point map, as DUSt3R and ColonAdapter estimate it.

Convention:
    ``points`` are in the camera frame of the view they were predicted for (OpenCV axes, z forward); pixel
    (u, v) = (column, row) on the integer grid, centred on the principal point (default (W/2, H/2)). Both
    focals are equal (square pixels). See :mod:`geoadapt.conventions`.
"""

from __future__ import annotations

import math
from typing import Optional

import torch

from geoadapt.checks import check_choice, check_in_range, check_shape
from geoadapt.geometry._shapes import check_floating
from geoadapt.geometry.camera import default_principal_point, pixel_grid

__all__ = ["estimate_focal", "focal_of_field_of_view", "FOCAL_MODES"]

FOCAL_MODES = ("weiszfeld", "median")

# Iteratively reweighted least squares divides by the residual; this floor keeps an exact fit finite.
_MIN_RESIDUAL = 1e-8


def focal_of_field_of_view(height: int, width: int, fov_degrees: float = 60.0) -> float:
    """The focal (pixels) at which the longer image side spans ``fov_degrees``: ``max(H, W) / (2 tan(fov/2))``."""
    return max(height, width) / (2 * math.tan(math.radians(fov_degrees) / 2))


def estimate_focal(points: torch.Tensor, pp: Optional[torch.Tensor] = None, iters: int = 10,
                   weights: Optional[torch.Tensor] = None, *, mode: str = "weiszfeld", min_focal: float = 0.0,
                   max_focal: float = math.inf) -> torch.Tensor:
    """Estimate the focal that projects each point to its own pixel, robustly (DUSt3R's estimator).

    With ``r = (x/z, y/z)`` per pixel (NaN and +-inf set to 0) and ``p`` the pixel centred on ``pp``, the
    ``'weiszfeld'`` mode minimises ``sum w |p - f r|`` over f: it starts from the least-squares focal
    ``sum(w r.p) / sum(w r.r)`` and runs ``iters`` reweighted least-squares steps with weights
    ``w / max(|p - f r|, 1e-8)``. The ``'median'`` mode is the median of the votes ``u z / x`` and ``v z / y``
    (NaN votes ignored; for an even count the lower middle value, as ``torch.nanmedian``). Finally f is clipped to
    ``[min_focal, max_focal] * focal_of_field_of_view(H, W, 60)``; the defaults (0, inf) only clip negative
    estimates to 0, as the official code does.

    Every pixel counts (no validity mask); ``weights`` gives a per-pixel weight instead. The weiszfeld estimate is
    differentiable in ``points`` (and ``weights``); the median one has the gradient of the selected vote.

    Args:
        points: ``[B, H, W, 3]`` points in the camera frame.
        pp: ``[B, 2]`` principal point (cx, cy); default (W/2, H/2).
        iters: reweighting iterations of the weiszfeld mode (DUSt3R: 10).
        weights: ``[B, H, W]`` non-negative pixel weights (weiszfeld mode only); default all ones.
        mode: ``'weiszfeld'`` or ``'median'``.
        min_focal: lower clip, in units of the 60-degree field-of-view focal.
        max_focal: upper clip, in the same units.

    Returns:
        ``[B]`` focal lengths in pixels, in the dtype of ``points`` (float32 for half-precision points).
    """
    dims = check_shape(points, "points", "B H W 3")
    check_floating(points, "points")
    check_choice(mode, "mode", FOCAL_MODES)
    check_in_range(iters, "iters", 0)
    check_in_range(min_focal, "min_focal", 0.0, max_focal)
    batch, height, width = dims["B"], dims["H"], dims["W"]
    # Half-precision sums over all pixels lose the estimate: work in at least float32.
    points = points.to(torch.promote_types(points.dtype, torch.float32))
    if pp is None:
        pp = default_principal_point(batch, height, width, device=points.device, dtype=points.dtype)
    check_shape(pp, "pp", "B 2", dims)
    pp = pp.to(points.dtype)
    centred = pixel_grid(height, width, device=points.device, dtype=points.dtype) - pp[:, None, None, :]
    centred = centred.reshape(batch, -1, 2)
    xyz = points.reshape(batch, -1, 3)

    if mode == "median":
        if weights is not None:
            raise ValueError("weights are only supported with mode='weiszfeld', got mode='median'")
        votes = centred * xyz[..., 2:3] / xyz[..., :2]
        focal = torch.nanmedian(votes.transpose(1, 2).reshape(batch, -1), dim=-1).values
    else:
        if weights is None:
            weights = torch.ones_like(xyz[..., 0])
        else:
            check_shape(weights, "weights", "B H W", dims)
            weights = weights.reshape(batch, -1).to(points.dtype)
        ratio = (xyz[..., :2] / xyz[..., 2:3]).nan_to_num(nan=0.0, posinf=0.0, neginf=0.0)
        dot_ratio_pixel = (ratio * centred).sum(-1)
        dot_ratio_ratio = ratio.square().sum(-1)
        focal = (weights * dot_ratio_pixel).sum(-1) / (weights * dot_ratio_ratio).sum(-1)
        for _ in range(iters):
            residual = (centred - focal[:, None, None] * ratio).norm(dim=-1)
            reweighted = weights / residual.clamp(min=_MIN_RESIDUAL)
            focal = (reweighted * dot_ratio_pixel).sum(-1) / (reweighted * dot_ratio_ratio).sum(-1)

    focal_base = focal_of_field_of_view(height, width)
    return focal.clamp(min=min_focal * focal_base, max=max_focal * focal_base)
