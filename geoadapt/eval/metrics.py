"""Evaluation metrics of the colonoscopy-geometry literature: depth, trajectories and point maps.

Every function takes torch tensors or numpy arrays, computes in float64 on the CPU and returns Python floats.
Protocols: Monodepth2's per-image depth metrics, evo's Sim(3)-aligned ATE / RPE (as MonST3R reports them),
SfMLearner's 5-frame-snippet ATE, the SimCol3D challenge's median pose errors, per-pair rotation and
translation-direction errors with their AUC (VGGT / ColonAdapter's ``pose_error.py`` style), and nearest-neighbour
accuracy and completeness of point clouds.

Convention:
    Trajectories are ``world_from_cam [N, 4, 4]`` (camera-to-world: the translation is the camera centre);
    relative poses for :func:`ate_sfm5` and the SimCol3D metrics are ``rel[i] = cam_i_from_cam_{i+1}``
    (:func:`relative_poses`). See :mod:`geoadapt.conventions`.
"""

from __future__ import annotations

from typing import Dict, Union

import numpy as np
import torch
from scipy.spatial import cKDTree

from geoadapt.checks import ShapeError, check_choice, check_in_range, check_same_shape, check_shape
from geoadapt.geometry.alignment import umeyama
from geoadapt.geometry.se3 import rotation_angle, se3_inverse

__all__ = [
    "DEPTH_METRIC_KEYS",
    "depth_errors",
    "depth_metrics",
    "align_trajectory",
    "ate_sim3",
    "ate_sim3_rmse",
    "rpe",
    "pair_pose_errors",
    "ate_sfm5",
    "relative_poses",
    "chain_relative_poses",
    "simcol_pose_metrics",
    "simcol_ate_median",
    "pointmap_metrics",
]

ArrayLike = Union[torch.Tensor, np.ndarray]

DEPTH_METRIC_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
POINTMAP_ALIGNMENTS = ("median", "sim3", "none")


def _as_float64(value: ArrayLike, name: str) -> torch.Tensor:
    if isinstance(value, np.ndarray):
        value = torch.from_numpy(value)
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor or numpy array, got {type(value).__name__}")
    return value.detach().to("cpu", torch.float64)


def _median(values: torch.Tensor) -> float:
    # The mean of the two middle values for an even count, as numpy's (torch.median takes the lower one).
    return float(np.median(values.numpy()))


def depth_errors(gt: ArrayLike, pred: ArrayLike) -> Dict[str, float]:
    """Monodepth2's error measures between matching positive depths (no masking, scaling or clamping).

    Args:
        gt: ``[N]`` ground-truth depths (positive).
        pred: ``[N]`` predicted depths (positive).

    Returns:
        ``abs_rel`` mean |g - p| / g, ``sq_rel`` mean (g - p)^2 / g, ``rmse``, ``rmse_log`` (natural log),
        ``a1, a2, a3`` the fractions with max(g/p, p/g) below 1.25, 1.25^2, 1.25^3.
    """
    gt, pred = _as_float64(gt, "gt"), _as_float64(pred, "pred")
    check_same_shape(gt, pred, "gt", "pred")
    ratio = torch.maximum(gt / pred, pred / gt)
    return {
        "abs_rel": float(((gt - pred).abs() / gt).mean()),
        "sq_rel": float(((gt - pred).square() / gt).mean()),
        "rmse": float((gt - pred).square().mean().sqrt()),
        "rmse_log": float((gt.log() - pred.log()).square().mean().sqrt()),
        "a1": float((ratio < 1.25).double().mean()),
        "a2": float((ratio < 1.25 ** 2).double().mean()),
        "a3": float((ratio < 1.25 ** 3).double().mean()),
    }


def depth_metrics(pred: ArrayLike, gt: ArrayLike, min_depth: float, max_depth: float,
                  median_scaling: bool = True) -> Dict[str, float]:
    """Per-image depth metrics averaged over images (the Monodepth2 protocol of AF-SfMLearner, EndoDAC, ColonAdapter).

    Per image: valid pixels are ``min_depth < gt < max_depth``; with ``median_scaling`` the prediction is
    multiplied by ``s = median(gt) / median(pred)`` over them; then clamped to ``[min_depth, max_depth]`` and
    compared with :func:`depth_errors`. Images without a valid pixel are skipped (``num_images`` counts the rest).
    Resize the prediction to the ground truth's resolution first.

    Args:
        pred: ``[H, W]`` or ``[B, H, W]`` predicted depth.
        gt: ground-truth depth, same shape.
        min_depth: lower depth cap (Monodepth2: 1e-3).
        max_depth: upper depth cap (e.g. 100 mm on C3VD, 150 mm on SCARED / Hamlyn); name it in every table.
        median_scaling: apply the per-image median scaling (for scale-ambiguous predictions).

    Returns:
        the mean over images of each of :data:`DEPTH_METRIC_KEYS`, plus ``scale_ratio`` (mean of s),
        ``scale_ratio_std`` (standard deviation of s), ``scale_ratio_median`` and ``num_images``
        (s = 1 without median scaling).
    """
    pred, gt = _as_float64(pred, "pred"), _as_float64(gt, "gt")
    check_same_shape(pred, gt, "pred", "gt")
    if pred.dim() == 2:
        pred, gt = pred[None], gt[None]
    check_shape(pred, "pred", "B H W")
    check_in_range(min_depth, "min_depth", 0.0, max_depth, high_inclusive=False)
    per_image, ratios = [], []
    for pred_image, gt_image in zip(pred, gt):
        valid = (gt_image > min_depth) & (gt_image < max_depth)
        if not bool(valid.any()):
            continue
        p, g = pred_image[valid], gt_image[valid]
        ratio = _median(g) / _median(p) if median_scaling else 1.0
        ratios.append(ratio)
        per_image.append(depth_errors(g, (p * ratio).clamp(min_depth, max_depth)))
    if not per_image:
        raise ValueError(f"gt has no pixel with {min_depth} < depth < {max_depth} in any of its {len(gt)} images")
    result = {key: float(np.mean([errors[key] for errors in per_image])) for key in DEPTH_METRIC_KEYS}
    result.update(scale_ratio=float(np.mean(ratios)), scale_ratio_std=float(np.std(ratios)),
                  scale_ratio_median=float(np.median(ratios)), num_images=len(per_image))
    return result


def _check_trajectories(pred: ArrayLike, gt: ArrayLike, min_poses: int = 2):
    pred, gt = _as_float64(pred, "pred"), _as_float64(gt, "gt")
    dims = check_shape(pred, "pred", "N 4 4")
    check_shape(gt, "gt", "N 4 4", dims)
    if dims["N"] < min_poses:
        raise ShapeError(f"pred and gt must hold at least {min_poses} poses ([N, 4, 4]), got N={dims['N']}")
    return pred, gt


def align_trajectory(pred_world_from_cam: ArrayLike, gt_world_from_cam: ArrayLike,
                     with_scale: bool = True) -> torch.Tensor:
    """Align a predicted trajectory to the ground truth by Umeyama on the camera centres (as evo's ``align``).

    The fitted ``(s, R, t)`` maps each pose to ``[R R_i | s R t_i + t]``.

    Args:
        pred_world_from_cam: ``[N, 4, 4]`` predicted camera-to-world poses.
        gt_world_from_cam: ``[N, 4, 4]`` ground-truth camera-to-world poses.
        with_scale: fit a similarity (Sim(3)); otherwise a rigid motion.

    Returns:
        ``[N, 4, 4]`` float64, the aligned predicted poses.
    """
    pred, gt = _check_trajectories(pred_world_from_cam, gt_world_from_cam)
    scale, rotation, translation = umeyama(pred[None, :, :3, 3], gt[None, :, :3, 3], with_scale=with_scale)
    aligned = pred.clone()
    aligned[:, :3, :3] = rotation[0] @ pred[:, :3, :3]
    aligned[:, :3, 3] = scale[0] * pred[:, :3, 3] @ rotation[0].T + translation[0]
    return aligned


def ate_sim3(pred_world_from_cam: ArrayLike, gt_world_from_cam: ArrayLike) -> float:
    """Absolute trajectory error: RMSE of the camera centres after Umeyama Sim(3) alignment.

    Equals ``evo.main_ape.ape(ref, est, PoseRelation.translation_part, align=True, correct_scale=True)
    .stats["rmse"]`` (MonST3R / CUT3R's ATE).

    Args:
        pred_world_from_cam: ``[N, 4, 4]`` predicted camera-to-world poses.
        gt_world_from_cam: ``[N, 4, 4]`` ground-truth camera-to-world poses (N >= 2).

    Returns:
        the ATE in the ground truth's units.
    """
    aligned = align_trajectory(pred_world_from_cam, gt_world_from_cam)
    gt = _as_float64(gt_world_from_cam, "gt_world_from_cam")
    return float((aligned[:, :3, 3] - gt[:, :3, 3]).square().sum(-1).mean().sqrt())


ate_sim3_rmse = ate_sim3
"""Alias of :func:`ate_sim3` (the name of the protocol notes)."""


def rpe(pred: ArrayLike, gt: ArrayLike, delta: int = 1, *, all_pairs: bool = False) -> Dict[str, float]:
    """Relative pose error after Sim(3) alignment, as evo's ``main_rpe.rpe(..., align=True, correct_scale=True)``.

    For each pair (i, j = i + delta) the error is ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` (Q ground truth, P the
    aligned prediction); ``trans`` is the RMSE of |translation of E| and ``rot_deg`` the RMSE of the rotation
    angle of E in degrees. Pairs are those of evo: consecutive ids 0, delta, 2 delta, ... or, with ``all_pairs``,
    every (i, i + delta).

    Args:
        pred: ``[N, 4, 4]`` predicted camera-to-world poses.
        gt: ``[N, 4, 4]`` ground-truth camera-to-world poses.
        delta: frame distance of a pair (MonST3R: 1).
        all_pairs: use every pair at distance ``delta`` instead of evo's default stride.

    Returns:
        ``{"trans": float, "rot_deg": float}``.
    """
    pred, gt = _check_trajectories(pred, gt)
    check_in_range(delta, "delta", 1, len(gt) - 1)
    aligned = align_trajectory(pred, gt)
    starts = torch.arange(len(gt) - delta) if all_pairs else torch.arange(0, len(gt), delta)[:-1]
    ends = starts + delta
    relative_gt = se3_inverse(gt[starts]) @ gt[ends]
    relative_pred = se3_inverse(aligned[starts]) @ aligned[ends]
    error = se3_inverse(relative_gt) @ relative_pred
    trans = error[:, :3, 3].norm(dim=-1)
    rot_deg = torch.rad2deg(rotation_angle(error[:, :3, :3]))
    return {"trans": float(trans.square().mean().sqrt()), "rot_deg": float(rot_deg.square().mean().sqrt())}


def pair_pose_errors(pred: ArrayLike, gt: ArrayLike, delta: int = 1, max_threshold: int = 30) -> Dict[str, float]:
    """Per-pair errors of the relative poses, without any alignment: what a Sim(3)-aligned ATE cannot see.

    For every pair (i, i + delta): the rotation error (angle of ``R_gt^T R_pred``) and the translation-direction
    error (angle between the relative translations, each in camera i's frame; scale-free, and the sign counts: a
    reversed direction is 180 degrees off, which a Sim(3) alignment of a whole trajectory can rotate away). A
    zero-length translation has no direction and counts as 90 degrees.

    Args:
        pred: ``[N, 4, 4]`` predicted camera-to-world poses.
        gt: ``[N, 4, 4]`` ground-truth camera-to-world poses.
        delta: frame distance of a pair.
        max_threshold: the AUC's upper threshold in degrees.

    Returns:
        ``{"rot_deg", "trans_dir_deg"}`` (means over pairs) and ``"auc"``: the area under the curve of the share
        of pairs whose max(rotation, direction) error is below t, for t = 1 ... ``max_threshold`` degrees, divided by
        ``max_threshold`` (VGGT's histogram form; 1 is perfect).
    """
    pred, gt = _check_trajectories(pred, gt)
    check_in_range(delta, "delta", 1, len(gt) - 1)
    check_in_range(max_threshold, "max_threshold", 1)
    relative_pred, relative_gt = relative_poses(pred, delta), relative_poses(gt, delta)
    rot_deg = torch.rad2deg(rotation_angle(relative_gt[:, :3, :3].transpose(1, 2) @ relative_pred[:, :3, :3]))
    cosine = torch.nn.functional.cosine_similarity(relative_pred[:, :3, 3], relative_gt[:, :3, 3], dim=-1, eps=1e-12)
    trans_dir_deg = torch.rad2deg(torch.arccos(cosine.clamp(-1.0, 1.0)))
    worst = torch.maximum(rot_deg, trans_dir_deg)
    thresholds = torch.arange(1, max_threshold + 1, dtype=worst.dtype)
    auc = (worst[None, :] < thresholds[:, None]).double().mean(dim=1).mean()
    return {"rot_deg": float(rot_deg.mean()), "trans_dir_deg": float(trans_dir_deg.mean()), "auc": float(auc)}


def relative_poses(world_from_cam: ArrayLike, delta: int = 1) -> torch.Tensor:
    """Relative poses between frames ``delta`` apart: ``rel[i] = cam_i_from_cam_{i+delta} = P_i^-1 P_{i+delta}``.

    Args:
        world_from_cam: ``[N, 4, 4]`` camera-to-world poses.
        delta: frame distance.

    Returns:
        ``[N - delta, 4, 4]`` float64.
    """
    poses = _as_float64(world_from_cam, "world_from_cam")
    check_shape(poses, "world_from_cam", "N 4 4")
    check_in_range(delta, "delta", 1, len(poses) - 1)
    return se3_inverse(poses[:-delta]) @ poses[delta:]


def chain_relative_poses(relative: ArrayLike) -> torch.Tensor:
    """Chain ``rel[i] = cam_i_from_cam_{i+1}`` from the identity: ``[N-1, 4, 4] -> [N, 4, 4]`` poses in the frame
    of the first camera (``cam_0_from_cam_k = rel[0] @ ... @ rel[k-1]``); the inverse of :func:`relative_poses`
    up to the first pose."""
    relative = _as_float64(relative, "relative")
    check_shape(relative, "relative", "N 4 4")
    poses = [torch.eye(4, dtype=relative.dtype)]
    for step in relative:
        poses.append(poses[-1] @ step)
    return torch.stack(poses)


def ate_sfm5(pred_rel: ArrayLike, gt_rel: ArrayLike, track_length: int = 5) -> Dict[str, float]:
    """SfMLearner's snippet ATE (AF-SfMLearner / EndoDAC ``evaluate_pose.py`` on SCARED).

    For each start i, ``track_length - 1`` relative poses are chained into positions (the first at the origin)
    for prediction and ground truth; the first positions are made equal, the scale
    ``s = sum(g . p) / sum(p . p)`` is fitted and the snippet error is ``sqrt(sum_k |s p_k - g_k|^2) / n`` with n
    the snippet's number of positions. **This is not an RMSE**: the root is divided by n, not taken of the mean.
    As in the original, starts run over every relative pose, so the last snippets are shorter.

    Pass prediction and ground truth in the same convention. ``rel[i] = cam_i_from_cam_{i+1}``
    (:func:`relative_poses`) makes the chained translations the true camera centres; AF-SfMLearner's script
    chains the inverses (``cam_{i+1}_from_cam_i``) for both, which gives different numbers: use its convention to
    reproduce its tables.

    Args:
        pred_rel: ``[N-1, 4, 4]`` predicted relative poses between consecutive frames.
        gt_rel: ``[N-1, 4, 4]`` ground-truth relative poses.
        track_length: frames per snippet (5).

    Returns:
        ``{"mean": float, "std": float, "num_snippets": int}`` over snippets.
    """
    pred, gt = _check_trajectories(pred_rel, gt_rel, min_poses=1)
    check_in_range(track_length, "track_length", 2)
    errors = []
    for start in range(len(gt)):
        pred_xyz = chain_relative_poses(pred[start:start + track_length - 1])[:, :3, 3]
        gt_xyz = chain_relative_poses(gt[start:start + track_length - 1])[:, :3, 3]
        pred_xyz = pred_xyz + (gt_xyz[0] - pred_xyz[0])
        scale = (gt_xyz * pred_xyz).sum() / pred_xyz.square().sum()
        errors.append(float((scale * pred_xyz - gt_xyz).square().sum().sqrt()) / len(gt_xyz))
    return {"mean": float(np.mean(errors)), "std": float(np.std(errors)), "num_snippets": len(errors)}


def simcol_pose_metrics(pred_rel: ArrayLike, gt_rel: ArrayLike) -> Dict[str, float]:
    """The SimCol3D challenge pose metrics (``anitarau/simcol`` ``evaluation/eval_synthetic_pose.py``).

    Both relative-pose sequences are chained from the identity (:func:`chain_relative_poses`); the predicted
    positions are multiplied by the least-squares scale of the relative translations,
    ``s = sum(t_gt . t_pred) / sum(t_pred . t_pred)``; then ``ate`` is the **median** over frames of the position
    error, and ``rte`` / ``rot_deg`` the medians over consecutive pairs of the translation norm / rotation angle
    (degrees) of ``E = (Q_i^-1 Q_{i+1})^-1 (P_i^-1 P_{i+1})``. One sequence per call (the challenge reports each
    trajectory). Unlike :func:`ate_sim3` there is no rotation alignment: the trajectories share their first pose.

    Args:
        pred_rel: ``[N-1, 4, 4]`` predicted ``cam_i_from_cam_{i+1}`` (what the challenge's pose files hold).
        gt_rel: ``[N-1, 4, 4]`` ground truth, same convention (:func:`relative_poses` of the trajectory).

    Returns:
        ``{"ate", "rte", "rot_deg", "scale"}`` (distances in the ground truth's units: cm on SimCol3D).
    """
    pred_rel, gt_rel = _check_trajectories(pred_rel, gt_rel, min_poses=1)
    scale = float((gt_rel[:, :3, 3] * pred_rel[:, :3, 3]).sum() / pred_rel[:, :3, 3].square().sum())
    scaled_rel = pred_rel.clone()
    scaled_rel[:, :3, 3] *= scale
    pred, gt = chain_relative_poses(scaled_rel), chain_relative_poses(gt_rel)
    error = se3_inverse(relative_poses(gt)) @ relative_poses(pred)
    return {
        "ate": float(np.median((pred[:, :3, 3] - gt[:, :3, 3]).norm(dim=-1).numpy())),
        "rte": float(np.median(error[:, :3, 3].norm(dim=-1).numpy())),
        "rot_deg": float(np.median(torch.rad2deg(rotation_angle(error[:, :3, :3])).numpy())),
        "scale": scale,
    }


def simcol_ate_median(pred_rel: ArrayLike, gt_rel: ArrayLike) -> float:
    """The SimCol3D challenge ATE: ``simcol_pose_metrics(pred_rel, gt_rel)["ate"]`` (a median, not an RMSE)."""
    return simcol_pose_metrics(pred_rel, gt_rel)["ate"]


def pointmap_metrics(pred_points: ArrayLike, gt_points: ArrayLike, mask: ArrayLike = None, *,
                     align: str = "median") -> Dict[str, float]:
    """Accuracy and completeness of a predicted point map (one cloud per call), plus depth errors on z.

    Points are used where ``mask`` is set and both points are finite (and, for the median alignment, both z are
    positive). The prediction is
    first scaled by ``median(gt z) / median(pred z)`` (``align='median'``, the depth protocol's normalisation),
    or aligned by Umeyama Sim(3) on the corresponding points (``'sim3'``, Spann3R / CUT3R), or left as is
    (``'none'``). Then ``accuracy`` = mean distance from each predicted point to its nearest ground-truth point,
    ``completeness`` = mean distance from each ground-truth point to its nearest predicted point (KD-tree), and
    ``sq_rel``, ``rmse_log`` compare the z of corresponding points where both are positive (meaningful when both
    clouds are in the camera frame).

    Args:
        pred_points: ``[..., 3]`` predicted points (camera frame for the median alignment).
        gt_points: ``[..., 3]`` ground-truth points, same shape.
        mask: ``[...]`` bool, the pixels to evaluate; default all.
        align: ``'median'``, ``'sim3'`` or ``'none'``.

    Returns:
        ``{"accuracy", "completeness", "sq_rel", "rmse_log", "scale", "num_points"}`` (distances in the ground
        truth's units; ``scale`` is the median ratio, the Sim(3) scale or 1).
    """
    pred, gt = _as_float64(pred_points, "pred_points"), _as_float64(gt_points, "gt_points")
    check_shape(pred, "pred_points", "... 3")
    check_same_shape(pred, gt, "pred_points", "gt_points")
    check_choice(align, "align", POINTMAP_ALIGNMENTS)
    valid = torch.isfinite(pred).all(-1) & torch.isfinite(gt).all(-1)
    if align == "median":
        valid &= (pred[..., 2] > 0) & (gt[..., 2] > 0)
    if mask is not None:
        mask = _as_float64(mask, "mask").bool()
        if tuple(mask.shape) != tuple(pred.shape[:-1]):
            raise ShapeError(f"mask must have shape {list(pred.shape[:-1])} (pred_points without its last dim), "
                             f"got {list(mask.shape)}")
        valid &= mask
    pred, gt = pred[valid], gt[valid]
    if len(gt) < 3:
        raise ValueError(f"pointmap_metrics needs at least 3 valid points, got {len(gt)}")
    if align == "median":
        scale = _median(gt[:, 2]) / _median(pred[:, 2])
        pred = pred * scale
    elif align == "sim3":
        scale_t, rotation, translation = umeyama(pred[None], gt[None])
        scale = float(scale_t[0])
        pred = scale * pred @ rotation[0].T + translation[0]
    else:
        scale = 1.0
    accuracy = cKDTree(gt.numpy()).query(pred.numpy())[0].mean()
    completeness = cKDTree(pred.numpy()).query(gt.numpy())[0].mean()
    positive = (pred[:, 2] > 0) & (gt[:, 2] > 0)
    z_errors = depth_errors(gt[positive, 2], pred[positive, 2])
    return {"accuracy": float(accuracy), "completeness": float(completeness), "sq_rel": z_errors["sq_rel"],
            "rmse_log": z_errors["rmse_log"], "scale": scale, "num_points": int(len(gt))}
