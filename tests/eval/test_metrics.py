import copy
import math

import numpy as np
import pytest
import torch
from evo import main_ape, main_rpe
from evo.core.metrics import PoseRelation, Unit
from evo.core.trajectory import PosePath3D
from hypothesis import given, settings
from hypothesis import strategies as st

from geoadapt.checks import ShapeError
from geoadapt.eval import (
    ate_sfm5,
    ate_sim3,
    ate_sim3_rmse,
    chain_relative_poses,
    depth_errors,
    depth_metrics,
    pair_pose_errors,
    pointmap_metrics,
    relative_poses,
    rpe,
    simcol_ate_median,
    simcol_pose_metrics,
)
from geoadapt.geometry import axis_angle_to_matrix, se3_from_rotation_translation, se3_inverse

MIN_DEPTH, MAX_DEPTH = 1e-3, 150.0


def _gt_depth(batch=3, height=8, width=10):
    return torch.rand(batch, height, width, dtype=torch.float64) * 80 + 5


def test_depth_metrics_of_ground_truth_are_perfect():
    gt = _gt_depth()
    metrics = depth_metrics(gt, gt, MIN_DEPTH, MAX_DEPTH)
    for key in ("abs_rel", "sq_rel", "rmse", "rmse_log"):
        assert metrics[key] == pytest.approx(0.0, abs=1e-12)
    assert (metrics["a1"], metrics["a2"], metrics["a3"]) == (1.0, 1.0, 1.0)
    assert metrics["scale_ratio"] == pytest.approx(1.0) and metrics["num_images"] == 3


def test_known_perturbation_without_median_scaling():
    gt = _gt_depth()
    metrics = depth_metrics(1.1 * gt, gt, MIN_DEPTH, MAX_DEPTH, median_scaling=False)
    assert metrics["abs_rel"] == pytest.approx(0.1)
    assert metrics["rmse_log"] == pytest.approx(math.log(1.1))
    expected_sq_rel = np.mean([0.01 * image.mean().item() for image in gt])
    expected_rmse = np.mean([0.1 * image.square().mean().sqrt().item() for image in gt])
    assert metrics["sq_rel"] == pytest.approx(expected_sq_rel)
    assert metrics["rmse"] == pytest.approx(expected_rmse)
    assert metrics["a1"] == 1.0 and metrics["scale_ratio"] == 1.0
    # 1.3 x is outside the first threshold (1.25) but inside the second.
    metrics = depth_metrics(1.3 * gt, gt, MIN_DEPTH, MAX_DEPTH, median_scaling=False)
    assert (metrics["a1"], metrics["a2"]) == (0.0, 1.0)


def test_median_scaling_is_per_image_and_reported():
    gt = _gt_depth()
    scales = torch.tensor([2.0, 0.5, 4.0], dtype=torch.float64)
    metrics = depth_metrics(gt * scales[:, None, None], gt, MIN_DEPTH, MAX_DEPTH)
    assert metrics["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert metrics["scale_ratio"] == pytest.approx(float(np.mean(1 / scales.numpy())))
    assert metrics["scale_ratio_std"] == pytest.approx(float(np.std(1 / scales.numpy())))
    assert metrics["scale_ratio_median"] == pytest.approx(0.5)


def test_invalid_ground_truth_is_ignored_and_prediction_clamped():
    gt = _gt_depth(batch=1)
    pred = gt.clone()
    gt[0, 0, :3] = 0.0  # invalid (not above min_depth)
    gt[0, 1, :3] = MAX_DEPTH + 10  # invalid (not below max_depth)
    pred[0, 0, :3] = 1e6
    assert depth_metrics(pred, gt, MIN_DEPTH, MAX_DEPTH, median_scaling=False)["abs_rel"] == 0.0
    pred[0, 2, 0] = 1e6  # a valid pixel: clamped to max_depth
    errors = depth_metrics(pred, gt, MIN_DEPTH, MAX_DEPTH, median_scaling=False)
    valid = (gt > MIN_DEPTH) & (gt < MAX_DEPTH)
    expected = ((MAX_DEPTH - gt[0, 2, 0]) / gt[0, 2, 0]).item() / int(valid.sum())
    assert errors["abs_rel"] == pytest.approx(expected)


def test_depth_metrics_accept_numpy_and_single_images():
    gt = _gt_depth(batch=1)[0].numpy()
    assert depth_metrics(gt * 2, gt, MIN_DEPTH, MAX_DEPTH)["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert depth_errors(torch.tensor([1.0, 2.0]), torch.tensor([2.0, 2.0]))["abs_rel"] == pytest.approx(0.5)


def test_depth_metrics_bad_input():
    with pytest.raises(ShapeError, match="pred and gt must have the same shape"):
        depth_metrics(torch.rand(2, 4, 4), torch.rand(2, 4, 5), MIN_DEPTH, MAX_DEPTH)
    with pytest.raises(ValueError, match="no pixel with"):
        depth_metrics(torch.rand(1, 4, 4), torch.zeros(1, 4, 4), MIN_DEPTH, MAX_DEPTH)


def _trajectory(generator, count):
    rotation = axis_angle_to_matrix(torch.randn(count, 3, dtype=torch.float64, generator=generator) * 0.5)
    translation = torch.cumsum(torch.randn(count, 3, dtype=torch.float64, generator=generator), 0)
    return se3_from_rotation_translation(rotation, translation)


def _evo_path(poses):
    return PosePath3D(poses_se3=[pose for pose in poses.numpy()])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2 ** 16), count=st.integers(4, 25), delta=st.integers(1, 3))
def test_ate_and_rpe_equal_evo_with_sim3_alignment(seed, count, delta):
    generator = torch.Generator().manual_seed(seed)
    gt, pred = _trajectory(generator, count), _trajectory(generator, count)
    ref, est = _evo_path(gt), _evo_path(pred)
    expected_ate = main_ape.ape(copy.deepcopy(ref), copy.deepcopy(est), PoseRelation.translation_part,
                                align=True, correct_scale=True).stats["rmse"]
    assert ate_sim3(pred, gt) == pytest.approx(expected_ate, rel=1e-6, abs=1e-9)
    errors = rpe(pred, gt, delta)
    for relation, key in ((PoseRelation.translation_part, "trans"), (PoseRelation.rotation_angle_deg, "rot_deg")):
        expected = main_rpe.rpe(copy.deepcopy(ref), copy.deepcopy(est), relation, delta=delta,
                                delta_unit=Unit.frames, align=True, correct_scale=True).stats["rmse"]
        assert errors[key] == pytest.approx(expected, rel=1e-6, abs=1e-9)


def test_trajectory_metrics_are_invariant_to_a_similarity_of_the_prediction():
    generator = torch.Generator().manual_seed(3)
    gt = _trajectory(generator, 12)
    world_change = se3_from_rotation_translation(axis_angle_to_matrix(torch.tensor([0.3, -1.0, 2.0],
                                                                                   dtype=torch.float64)),
                                                 torch.tensor([5.0, -2.0, 1.0], dtype=torch.float64))
    pred = world_change @ gt
    pred[:, :3, 3] *= 3.0
    assert ate_sim3(pred, gt) == pytest.approx(0.0, abs=1e-9)
    assert ate_sim3_rmse is ate_sim3
    errors = rpe(pred, gt, all_pairs=True)
    assert errors["trans"] == pytest.approx(0.0, abs=1e-9) and errors["rot_deg"] == pytest.approx(0.0, abs=1e-5)
    shifted = gt.clone()
    shifted[::2, 0, 3] += 0.1  # alternating camera centres: after alignment the error is close to 0.05
    assert 0.0 < ate_sim3(shifted, gt) <= 0.05 + 1e-9


def test_pair_pose_errors_are_zero_under_a_similarity_and_see_a_reversed_direction_that_ate_hides():
    generator = torch.Generator().manual_seed(5)
    gt = _trajectory(generator, 10)
    world_change = se3_from_rotation_translation(axis_angle_to_matrix(torch.tensor([0.4, 0.1, -1.2],
                                                                                   dtype=torch.float64)),
                                                 torch.tensor([1.0, 2.0, -3.0], dtype=torch.float64))
    pred = world_change @ gt
    pred[:, :3, 3] *= 0.2
    errors = pair_pose_errors(pred, gt)
    assert errors["rot_deg"] == pytest.approx(0.0, abs=1e-5) and errors["trans_dir_deg"] == pytest.approx(0.0, abs=1e-5)
    assert errors["auc"] == 1.0
    # A camera driving forward along x, and a prediction driving backward: Sim(3) turns one onto the other.
    line = torch.eye(4, dtype=torch.float64).repeat(8, 1, 1)
    line[:, 0, 3] = torch.arange(8, dtype=torch.float64)
    backward = line.clone()
    backward[:, 0, 3] *= -1
    assert ate_sim3(backward, line) == pytest.approx(0.0, abs=1e-9)
    reversed_errors = pair_pose_errors(backward, line)
    assert reversed_errors["trans_dir_deg"] == pytest.approx(180.0) and reversed_errors["rot_deg"] == 0.0
    assert reversed_errors["auc"] == 0.0


def test_pair_pose_errors_known_rotation_error_auc_and_zero_motion():
    generator = torch.Generator().manual_seed(6)
    relative_gt = relative_poses(_trajectory(generator, 9))
    tilt = axis_angle_to_matrix(torch.tensor([0.0, math.radians(10.5), 0.0], dtype=torch.float64))
    relative_pred = relative_gt.clone()
    relative_pred[:, :3, :3] = relative_gt[:, :3, :3] @ tilt
    errors = pair_pose_errors(chain_relative_poses(relative_pred), chain_relative_poses(relative_gt))
    assert errors["rot_deg"] == pytest.approx(10.5, abs=1e-6) and errors["trans_dir_deg"] == pytest.approx(0.0, abs=1e-5)
    assert errors["auc"] == pytest.approx(20 / 30)   # every pair below t for t = 11 ... 30
    assert pair_pose_errors(chain_relative_poses(relative_pred), chain_relative_poses(relative_gt),
                            max_threshold=5)["auc"] == 0.0
    still = torch.eye(4, dtype=torch.float64).repeat(9, 1, 1)
    assert pair_pose_errors(still, chain_relative_poses(relative_gt))["trans_dir_deg"] == pytest.approx(90.0)
    with pytest.raises(ValueError, match="max_threshold"):
        pair_pose_errors(still, still, max_threshold=0)


def test_ate_sfm5_perfect_scaled_and_known_error():
    generator = torch.Generator().manual_seed(1)
    gt_rel = se3_inverse(_trajectory(generator, 9)[:-1]) @ _trajectory(generator, 9)[1:]
    result = ate_sfm5(gt_rel, gt_rel)
    assert result["mean"] == pytest.approx(0.0, abs=1e-12) and result["num_snippets"] == 8
    scaled = gt_rel.clone()
    scaled[:, :3, 3] *= 0.25
    assert ate_sfm5(scaled, gt_rel)["mean"] == pytest.approx(0.0, abs=1e-12)
    # One relative pose, orthogonal translations: the least-squares scale is 0, the error |g| / 2 (not an RMSE).
    pred = torch.eye(4, dtype=torch.float64)[None].clone()
    gt = pred.clone()
    pred[0, 0, 3], gt[0, 1, 3] = 1.0, 3.0
    assert ate_sfm5(pred, gt)["mean"] == pytest.approx(1.5)


def _scattered_cloud(count=200):
    grid = torch.stack(torch.meshgrid(*[torch.arange(6, dtype=torch.float64)] * 3, indexing="ij"), -1)
    return (grid.reshape(-1, 3)[:count] * 10 + torch.tensor([0.0, 0.0, 20.0], dtype=torch.float64))


def test_pointmap_metrics_perfect_scaled_and_shifted():
    gt = _scattered_cloud()
    result = pointmap_metrics(gt, gt)
    assert result["accuracy"] == result["completeness"] == 0.0 and result["sq_rel"] == 0.0
    result = pointmap_metrics(2 * gt, gt)
    assert result["scale"] == pytest.approx(0.5) and result["accuracy"] == pytest.approx(0.0, abs=1e-12)
    shifted = gt + torch.tensor([0.0, 0.3, 0.4], dtype=torch.float64)  # 0.5 from every point, far from the others
    result = pointmap_metrics(shifted, gt, align="none")
    assert result["accuracy"] == pytest.approx(0.5) and result["completeness"] == pytest.approx(0.5)
    z_errors = depth_errors(gt[:, 2], shifted[:, 2])
    assert result["sq_rel"] == pytest.approx(z_errors["sq_rel"]) and result["rmse_log"] == pytest.approx(
        z_errors["rmse_log"])


def test_pointmap_metrics_mask_and_sim3_alignment():
    gt = _scattered_cloud().reshape(10, 20, 3)
    rotation = axis_angle_to_matrix(torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64))
    pred = 1.5 * gt @ rotation.T + 1.0
    mask = torch.ones(10, 20, dtype=torch.bool)
    mask[0] = False
    pred[0] = float("nan")
    result = pointmap_metrics(pred, gt, mask, align="sim3")
    assert result["accuracy"] == pytest.approx(0.0, abs=1e-9) and result["num_points"] == 180
    assert result["scale"] == pytest.approx(1 / 1.5)
    with pytest.raises(ShapeError, match=r"mask must have shape \[10, 20\]"):
        pointmap_metrics(pred, gt, mask[:5])


def test_relative_poses_and_chaining_round_trip():
    generator = torch.Generator().manual_seed(2)
    poses = _trajectory(generator, 6)
    relative = relative_poses(poses)
    assert relative.shape == (5, 4, 4)
    assert torch.allclose(chain_relative_poses(relative), se3_inverse(poses[:1]) @ poses, atol=1e-10)


def test_simcol_pose_metrics_perfect_scaled_and_known_error():
    generator = torch.Generator().manual_seed(4)
    gt_rel = relative_poses(_trajectory(generator, 10))
    scaled = gt_rel.clone()
    scaled[:, :3, 3] *= 5.0
    result = simcol_pose_metrics(scaled, gt_rel)
    assert result["scale"] == pytest.approx(0.2)
    assert result["ate"] == pytest.approx(0.0, abs=1e-9) and result["rte"] == pytest.approx(0.0, abs=1e-9)
    assert result["rot_deg"] == pytest.approx(0.0, abs=1e-5)
    # Four unit steps along x; the prediction's last step also moves 1 along y: scale 4/5, position errors
    # 0, .2, .4, .6, |(.8, .8)| -> median .4; step errors .2, .2, .2, |(.2, .8)| -> median .2.
    gt_rel = torch.eye(4, dtype=torch.float64).repeat(4, 1, 1)
    gt_rel[:, 0, 3] = 1.0
    pred_rel = gt_rel.clone()
    pred_rel[3, 1, 3] = 1.0
    result = simcol_pose_metrics(pred_rel, gt_rel)
    assert result["scale"] == pytest.approx(0.8)
    assert result["ate"] == pytest.approx(0.4) and result["rte"] == pytest.approx(0.2)
    assert simcol_ate_median(pred_rel, gt_rel) == result["ate"]
