"""Loss terms, each a pure function returning ``(loss, terms)`` plus a module twin in LOSSES; the objectives that
combine them are in :mod:`geoadapt.plugins.objectives`."""

from .completion import completion_loss, hide_patches, patchify, random_patch_mask
from .common import LossModule, masked_mean, mean_distance
from .focal import FocalConsistencyLoss, focal_consistency_loss
from .geometry import (
    GeometryConsistencyLoss,
    bidirectional_flow_consistency,
    bidirectional_pose_consistency,
    flow_consistency_term,
    geometry_consistency_loss,
    pose_consistency_term,
    shared_scale_normalisation,
    valid_points,
)
from .photometric import (
    ConfidencePhotometricLoss,
    PhotometricLoss,
    confidence_photometric_loss,
    confidence_weighted_loss,
    photometric_error,
    photometric_loss,
)
from .registration import AppearanceLoss, FlowRegistrationLoss, appearance_constraint_term, appearance_loss, \
    flow_registration_loss, laplacian_pyramid_l1
from .regression import (
    ConfRegr3DLoss,
    Regr3DLoss,
    Regr3DScaleShiftInvLoss,
    conf_regr3d_loss,
    normalise_pointmaps,
    regr3d_loss,
    regr3d_scale_shift_inv_loss,
)
from .smoothness import DepthSmoothnessLoss, appearance_smoothness, depth_smoothness_loss, edge_aware_smoothness
from .supervised import ground_truth_points, pair_correspondences

__all__ = [
    "ground_truth_points",
    "pair_correspondences",
    "completion_loss",
    "hide_patches",
    "patchify",
    "random_patch_mask",
    "LossModule",
    "masked_mean",
    "mean_distance",
    "photometric_error",
    "photometric_loss",
    "confidence_weighted_loss",
    "confidence_photometric_loss",
    "PhotometricLoss",
    "ConfidencePhotometricLoss",
    "valid_points",
    "shared_scale_normalisation",
    "flow_consistency_term",
    "pose_consistency_term",
    "bidirectional_flow_consistency",
    "bidirectional_pose_consistency",
    "geometry_consistency_loss",
    "GeometryConsistencyLoss",
    "focal_consistency_loss",
    "FocalConsistencyLoss",
    "edge_aware_smoothness",
    "depth_smoothness_loss",
    "appearance_smoothness",
    "DepthSmoothnessLoss",
    "laplacian_pyramid_l1",
    "flow_registration_loss",
    "appearance_constraint_term",
    "appearance_loss",
    "FlowRegistrationLoss",
    "AppearanceLoss",
    "normalise_pointmaps",
    "regr3d_loss",
    "conf_regr3d_loss",
    "regr3d_scale_shift_inv_loss",
    "Regr3DLoss",
    "ConfRegr3DLoss",
    "Regr3DScaleShiftInvLoss",
]
