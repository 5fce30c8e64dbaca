"""Camera pose from a point map with a known focal: PnP-RANSAC through OpenCV.

Convention:
    ``points[v, u]`` is the 3D point seen at pixel (u, v) (column, row, integer grid), expressed in any frame
    (call it ``points``); the result ``cam_from_points`` maps that frame into the OpenCV camera frame.
    See :mod:`geoadapt.conventions`.
"""

from __future__ import annotations

from typing import Optional, Tuple, Union

import cv2
import numpy as np
import torch

from geoadapt.checks import check_in_range, check_shape
from geoadapt.geometry.camera import pixel_grid

__all__ = ["pnp_ransac", "pnp_ransac_correspondences"]

# OpenCV's solvers need at least this many correspondences.
_MIN_POINTS = 4


def pnp_ransac(points: torch.Tensor, focal: float, pp: Optional[Tuple[float, float]] = None,
               mask: Optional[torch.Tensor] = None, reprojection_error: float = 5.0, iterations: int = 100,
               *, confidence: float = 0.99,
               return_inliers: bool = False) -> Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor]]:
    """Solve for the camera pose that projects each point to its own pixel (``cv2.solvePnPRansac``, SQPnP).

    Args:
        points: ``[H, W, 3]`` point map (pixel (u, v) holds ``points[v, u]``).
        focal: focal length in pixels (fx = fy).
        pp: principal point (cx, cy); default (W/2, H/2).
        mask: ``[H, W]`` bool, the pixels to use; default all with finite points.
        reprojection_error: RANSAC inlier threshold in pixels (DUSt3R uses 5).
        iterations: RANSAC iterations.
        confidence: RANSAC confidence.
        return_inliers: also return the ``[H, W]`` bool inlier mask.

    Returns:
        ``cam_from_points [4, 4]`` (float64 on the device of ``points``), and the inlier mask if asked.

    Raises:
        ValueError: fewer than 4 usable points.
        RuntimeError: OpenCV found no pose.
    """
    dims = check_shape(points, "points", "H W 3")
    check_in_range(focal, "focal", 0.0, low_inclusive=False)
    check_in_range(iterations, "iterations", 1)
    height, width = dims["H"], dims["W"]
    usable = torch.isfinite(points).all(-1)
    if mask is not None:
        check_shape(mask, "mask", "H W", dims)
        usable &= mask.bool()
    count = int(usable.sum())
    if count < _MIN_POINTS:
        raise ValueError(f"pnp_ransac needs at least {_MIN_POINTS} finite, masked points, got {count}")
    object_points = points[usable].detach().cpu().double()
    image_points = pixel_grid(height, width, dtype=torch.float64)[usable.cpu()]
    pp = (width / 2, height / 2) if pp is None else pp
    pose, inlier_ids = pnp_ransac_correspondences(object_points, image_points, focal, pp, reprojection_error,
                                                  iterations, confidence=confidence)
    pose = pose.to(points.device)
    if not return_inliers:
        return pose
    flat_ids = usable.cpu().flatten().nonzero()[:, 0]
    inliers = torch.zeros(height * width, dtype=torch.bool)
    inliers[flat_ids[inlier_ids]] = True
    return pose, inliers.reshape(height, width).to(points.device)


def pnp_ransac_correspondences(object_points: torch.Tensor, image_points: torch.Tensor, focal: float,
                               pp: Tuple[float, float], reprojection_error: float = 5.0, iterations: int = 100,
                               *, confidence: float = 0.99) -> Tuple[torch.Tensor, torch.Tensor]:
    """PnP-RANSAC (SQPnP) on sparse matches: ``object_points [N, 3]`` seen at ``image_points [N, 2]`` (u, v) pixels.

    Returns:
        ``(cam_from_points [4, 4] float64 on the CPU, inlier indices [M] long)``.

    Raises:
        ValueError: fewer than 4 matches. RuntimeError: OpenCV found no pose.
    """
    count = check_shape(object_points, "object_points", "N 3")["N"]
    check_shape(image_points, "image_points", "N 2", {"N": count})
    if count < _MIN_POINTS:
        raise ValueError(f"PnP needs at least {_MIN_POINTS} correspondences, got {count}")
    K = np.array([[focal, 0.0, float(pp[0])], [0.0, focal, float(pp[1])], [0.0, 0.0, 1.0]])
    found, rvec, tvec, inlier_ids = cv2.solvePnPRansac(
        object_points.detach().cpu().double().numpy(), image_points.detach().cpu().double().numpy(), K, None,
        iterationsCount=iterations, reprojectionError=reprojection_error, confidence=confidence,
        flags=cv2.SOLVEPNP_SQPNP)
    if not found:
        raise RuntimeError(f"cv2.solvePnPRansac found no pose from {count} points (focal {focal}, "
                           f"reprojection_error {reprojection_error})")
    cam_from_points = np.eye(4)
    cam_from_points[:3, :3] = cv2.Rodrigues(rvec)[0]
    cam_from_points[:3, 3] = tvec[:, 0]
    return torch.from_numpy(cam_from_points), torch.from_numpy(inlier_ids[:, 0]).long()
