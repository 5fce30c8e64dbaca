"""Evaluation: metrics and protocols."""

from geoadapt.eval.metrics import (
    DEPTH_METRIC_KEYS,
    align_trajectory,
    ate_sfm5,
    ate_sim3,
    ate_sim3_rmse,
    depth_errors,
    depth_metrics,
    pointmap_metrics,
    rpe,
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
    "pointmap_metrics",
]
