"""SE(3) helpers: thin wrappers over kornia that accept any leading batch shape.

Convention:
    Transforms are ``[..., 4, 4]`` homogeneous matrices named ``a_from_b`` (``p_a = a_from_b @ p_b``);
    composition is a plain matmul, ``a_from_c = a_from_b @ b_from_c``. Axis-angle vectors are the rotation axis
    times the angle in radians (see :mod:`geoadapt.conventions`).
"""

from __future__ import annotations

import torch
from kornia.geometry.conversions import (
    Rt_to_matrix4x4,
    axis_angle_to_rotation_matrix,
    rotation_matrix_to_axis_angle,
)
from kornia.geometry.linalg import inverse_transformation

from geoadapt.checks import ShapeError, check_shape

__all__ = [
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "rotation_angle",
    "se3_from_rotation_translation",
    "se3_inverse",
]


def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: ``[..., 3]`` axis-angle (radians) -> ``[..., 3, 3]`` rotation matrices."""
    check_shape(axis_angle, "axis_angle", "... 3")
    flat = axis_angle.reshape(-1, 3)
    return axis_angle_to_rotation_matrix(flat).reshape(*axis_angle.shape[:-1], 3, 3)


def matrix_to_axis_angle(rotation: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` rotation matrices -> ``[..., 3]`` axis-angle (radians, angle in [0, pi])."""
    check_shape(rotation, "rotation", "... 3 3")
    flat = rotation.reshape(-1, 3, 3)
    return rotation_matrix_to_axis_angle(flat).reshape(*rotation.shape[:-2], 3)


def rotation_angle(rotation: torch.Tensor) -> torch.Tensor:
    """The angle (radians, in [0, pi]) of ``[..., 3, 3]`` rotation matrices: ``[...]``."""
    return matrix_to_axis_angle(rotation).norm(dim=-1)


def se3_from_rotation_translation(rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Stack ``R [..., 3, 3]`` and ``t [..., 3]`` into ``[..., 4, 4]`` with ``p' = R p + t``."""
    check_shape(rotation, "rotation", "... 3 3")
    check_shape(translation, "translation", "... 3")
    if rotation.shape[:-2] != translation.shape[:-1]:
        raise ShapeError(f"rotation [..., 3, 3] and translation [..., 3] must share leading dims, got "
                         f"{list(rotation.shape)} and {list(translation.shape)}")
    lead = rotation.shape[:-2]
    matrix = Rt_to_matrix4x4(rotation.reshape(-1, 3, 3), translation.reshape(-1, 3, 1))
    return matrix.reshape(*lead, 4, 4)


def se3_inverse(transform: torch.Tensor) -> torch.Tensor:
    """Closed-form inverse of rigid ``[..., 4, 4]`` transforms: ``b_from_a = se3_inverse(a_from_b)``.

    Only valid for rigid transforms (the rotation block is transposed); use ``torch.linalg.inv`` for a similarity.
    """
    check_shape(transform, "transform", "... 4 4")
    flat = transform.reshape(-1, 4, 4)
    return inverse_transformation(flat).reshape(transform.shape)
