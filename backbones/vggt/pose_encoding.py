"""VGGT's 9-number camera encoding ``absT_quaR_FoV`` and its conversions.

``[0:3]`` translation t of the camera-from-world extrinsic ``[R | t]`` (OpenCV axes: x right, y down, z forward),
``[3:7]`` the rotation quaternion in **(x, y, z, w)** order (scalar last; need not be unit length),
``[7]`` vertical and ``[8]`` horizontal field of view in radians. Intrinsics put the principal point at the
image centre ``(W/2, H/2)``.

geoadapt's conventions use camera-to-world poses: :func:`pose_encoding_to_world_from_cam` returns
``world_from_cam = inverse([R | t]) = [R^T | -R^T t]``.
"""

from __future__ import annotations

from typing import Tuple

import torch
import torch.nn.functional as F

from geoadapt.geometry import se3_from_rotation_translation, se3_inverse

__all__ = ["quat_to_mat", "mat_to_quat", "pose_encoding_to_extri_intri", "extri_intri_to_pose_encoding",
           "closed_form_inverse_se3", "pose_encoding_to_world_from_cam"]


def quat_to_mat(quaternions: torch.Tensor) -> torch.Tensor:
    """``[..., 4]`` (x, y, z, w), any non-zero norm -> rotation matrices ``[..., 3, 3]``."""
    i, j, k, r = torch.unbind(quaternions, -1)
    two_s = 2.0 / (quaternions * quaternions).sum(-1)
    matrix = torch.stack((
        1 - two_s * (j * j + k * k), two_s * (i * j - k * r), two_s * (i * k + j * r),
        two_s * (i * j + k * r), 1 - two_s * (i * i + k * k), two_s * (j * k - i * r),
        two_s * (i * k - j * r), two_s * (j * k + i * r), 1 - two_s * (i * i + j * j)), -1)
    return matrix.reshape(quaternions.shape[:-1] + (3, 3))


def _sqrt_positive_part(x: torch.Tensor) -> torch.Tensor:
    """``sqrt(max(0, x))`` with a zero subgradient where ``x <= 0``."""
    positive = x > 0
    return torch.where(positive, torch.sqrt(torch.where(positive, x, torch.ones_like(x))), torch.zeros_like(x))


def mat_to_quat(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``[..., 3, 3]`` -> unit quaternions ``[..., 4]`` (x, y, z, w) with ``w >= 0``.

    Of the four algebraically equal candidates the best-conditioned one (largest denominator) is used.
    """
    if matrix.shape[-2:] != (3, 3):
        raise ValueError(f"mat_to_quat expects rotation matrices [..., 3, 3], got shape {list(matrix.shape)}")
    batch = matrix.shape[:-2]
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = torch.unbind(matrix.reshape(batch + (9,)), dim=-1)
    q_abs = _sqrt_positive_part(torch.stack([1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22,
                                             1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22], dim=-1))
    by_rijk = torch.stack([
        torch.stack([q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], dim=-1),
        torch.stack([m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20], dim=-1),
        torch.stack([m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21], dim=-1),
        torch.stack([m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2], dim=-1),
    ], dim=-2)
    candidates = by_rijk / (2.0 * q_abs[..., None].clamp(min=0.1))
    best = F.one_hot(q_abs.argmax(dim=-1), num_classes=4) > 0.5
    rijk = candidates[best, :].reshape(batch + (4,))
    xyzw = rijk[..., [1, 2, 3, 0]]
    return torch.where(xyzw[..., 3:4] < 0, -xyzw, xyzw)


def pose_encoding_to_extri_intri(pose_encoding: torch.Tensor, image_size_hw: Tuple[int, int],
                                 build_intrinsics: bool = True) -> Tuple[torch.Tensor, torch.Tensor]:
    """``[B, S, 9]`` -> camera-from-world extrinsics ``[B, S, 3, 4]`` and intrinsics ``[B, S, 3, 3]`` (float32) for
    an image of ``image_size_hw = (H, W)`` pixels (``fx = (W/2) / tan(fov_w/2)``, ``fy = (H/2) / tan(fov_h/2)``)."""
    translation, quaternion = pose_encoding[..., :3], pose_encoding[..., 3:7]
    fov_h, fov_w = pose_encoding[..., 7], pose_encoding[..., 8]
    extrinsics = torch.cat([quat_to_mat(quaternion), translation[..., None]], dim=-1)
    if not build_intrinsics:
        return extrinsics, None
    height, width = image_size_hw
    intrinsics = torch.zeros(pose_encoding.shape[:2] + (3, 3), device=pose_encoding.device)
    intrinsics[..., 0, 0] = (width / 2.0) / torch.tan(fov_w / 2.0)
    intrinsics[..., 1, 1] = (height / 2.0) / torch.tan(fov_h / 2.0)
    intrinsics[..., 0, 2] = width / 2
    intrinsics[..., 1, 2] = height / 2
    intrinsics[..., 2, 2] = 1.0
    return extrinsics, intrinsics


def extri_intri_to_pose_encoding(extrinsics: torch.Tensor, intrinsics: torch.Tensor,
                                 image_size_hw: Tuple[int, int]) -> torch.Tensor:
    """Camera-from-world ``[B, S, 3, 4]`` and intrinsics ``[B, S, 3, 3]`` -> pose encoding ``[B, S, 9]`` (float32)."""
    height, width = image_size_hw
    quaternion = mat_to_quat(extrinsics[:, :, :3, :3])
    fov_h = 2 * torch.atan((height / 2) / intrinsics[..., 1, 1])
    fov_w = 2 * torch.atan((width / 2) / intrinsics[..., 0, 0])
    return torch.cat([extrinsics[:, :, :3, 3], quaternion, fov_h[..., None], fov_w[..., None]], dim=-1).float()


def closed_form_inverse_se3(se3: torch.Tensor) -> torch.Tensor:
    """``[..., 3 or 4, 4]`` rigid transforms -> their inverses ``[..., 4, 4]`` (``[R^T | -R^T t]``)."""
    if se3.shape[-2:] not in ((3, 4), (4, 4)):
        raise ValueError(f"closed_form_inverse_se3 expects [..., 3, 4] or [..., 4, 4], got {list(se3.shape)}")
    return se3_inverse(se3_from_rotation_translation(se3[..., :3, :3], se3[..., :3, 3]))


def pose_encoding_to_world_from_cam(pose_encoding: torch.Tensor,
                                    image_size_hw: Tuple[int, int]) -> Tuple[torch.Tensor, torch.Tensor]:
    """``[B, S, 9]`` -> ``world_from_cam [B, S, 4, 4]`` (camera-to-world, world = camera 0 of the official
    model) and ``intrinsics [B, S, 3, 3]``."""
    extrinsics, intrinsics = pose_encoding_to_extri_intri(pose_encoding, image_size_hw)
    return closed_form_inverse_se3(extrinsics), intrinsics
