"""Evaluation: metrics and protocols."""

from geoadapt.eval.metrics import (
    DEPTH_METRIC_KEYS,
    align_trajectory,
    ate_sfm5,
    ate_sim3,
    ate_sim3_rmse,
    chain_relative_poses,
    depth_errors,
    depth_metrics,
    pointmap_metrics,
    relative_poses,
    rpe,
    simcol_ate_median,
    simcol_pose_metrics,
)

__all__ = [
    "DEPTH_METRIC_KEYS",
    "depth_errors",
    "depth_metrics",
    "align_trajectory",
    "ate_sim3",
    "ate_sim3_rmse",
    "rpe",
    "ate_sfm5",
    "relative_poses",
    "chain_relative_poses",
    "simcol_pose_metrics",
    "simcol_ate_median",
    "pointmap_metrics",
]
