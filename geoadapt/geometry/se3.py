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


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: ``aa [..., 3]`` axis-angle (radians) -> ``[..., 3, 3]`` rotation matrices."""
    check_shape(aa, "aa (axis-angle)", "... 3")
    return axis_angle_to_rotation_matrix(aa.reshape(-1, 3)).reshape(*aa.shape[:-1], 3, 3)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:  # noqa: N803 (the agreed API name)
    """``R [..., 3, 3]`` rotation matrices -> ``[..., 3]`` axis-angle (radians, angle in [0, pi])."""
    check_shape(R, "R (rotation)", "... 3 3")
    return rotation_matrix_to_axis_angle(R.reshape(-1, 3, 3)).reshape(*R.shape[:-2], 3)


def rotation_angle(R: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """The angle (radians, in [0, pi]) of ``R [..., 3, 3]`` rotation matrices: ``[...]``."""
    return matrix_to_axis_angle(R).norm(dim=-1)


def se3_from_rotation_translation(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Stack ``R [..., 3, 3]`` and ``t [..., 3]`` into ``[..., 4, 4]`` with ``p' = R p + t``."""
    check_shape(R, "R (rotation)", "... 3 3")
    check_shape(t, "t (translation)", "... 3")
    if R.shape[:-2] != t.shape[:-1]:
        raise ShapeError(f"R [..., 3, 3] and t [..., 3] must share leading dims, got {list(R.shape)} and "
                         f"{list(t.shape)}")
    matrix = Rt_to_matrix4x4(R.reshape(-1, 3, 3), t.reshape(-1, 3, 1))
    return matrix.reshape(*R.shape[:-2], 4, 4)


def se3_inverse(T: torch.Tensor) -> torch.Tensor:  # noqa: N803
    """Closed-form inverse of rigid ``T [..., 4, 4]``: ``b_from_a = se3_inverse(a_from_b)``.

    Only valid for rigid transforms (the rotation block is transposed); use ``torch.linalg.inv`` for a similarity.
    """
    check_shape(T, "T (transform)", "... 4 4")
    return inverse_transformation(T.reshape(-1, 4, 4)).reshape(T.shape)
