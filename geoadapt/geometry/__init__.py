"""Geometry core: small pure functions on tensors (conventions: :mod:`geoadapt.conventions`)."""

from geoadapt.geometry.alignment import procrustes, relative_pose_from_points, similarity_matrix, umeyama
from geoadapt.geometry.camera import (
    default_principal_point,
    depth_to_points,
    intrinsics_from_focal,
    pixel_grid,
    points_to_depth,
    project,
    transform_points,
)
from geoadapt.geometry.focal import FOCAL_MODES, estimate_focal, focal_of_field_of_view
from geoadapt.geometry.image import SSIM, ssim, ssim_dissimilarity
from geoadapt.geometry.occlusion import forward_backward_consistency, splatted_mass, visibility_from_splatting
from geoadapt.geometry.pnp import pnp_ransac, pnp_ransac_correspondences
from geoadapt.geometry.se3 import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    rotation_angle,
    se3_from_rotation_translation,
    se3_inverse,
)
from geoadapt.geometry.warp import flow_warp, inverse_warp, rigid_flow, sample_pixels

__all__ = [
    # camera
    "pixel_grid",
    "default_principal_point",
    "intrinsics_from_focal",
    "depth_to_points",
    "points_to_depth",
    "project",
    "transform_points",
    # se3
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "rotation_angle",
    "se3_from_rotation_translation",
    "se3_inverse",
    # focal
    "estimate_focal",
    "focal_of_field_of_view",
    "FOCAL_MODES",
    # warp
    "sample_pixels",
    "inverse_warp",
    "flow_warp",
    "rigid_flow",
    # image
    "ssim",
    "ssim_dissimilarity",
    "SSIM",
    # occlusion
    "splatted_mass",
    "visibility_from_splatting",
    "forward_backward_consistency",
    # alignment
    "umeyama",
    "procrustes",
    "similarity_matrix",
    "relative_pose_from_points",
    # pnp
    "pnp_ransac",
    "pnp_ransac_correspondences",
]
