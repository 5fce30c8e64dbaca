"""``benchmarks/domain_gap.py``: the pose rows and the cross-view check, on a few rendered generic scenes."""

import math

import pytest
import torch

import geoadapt
from geoadapt.data.scenes_io import write_scene
from geoadapt.data.synthetic import render_scene
from geoadapt.eval.evaluate import open_eval_dataset
from geoadapt.geometry import rotation_angle, se3_inverse
from geoadapt.plugins.losses.supervised import ground_truth_points


@pytest.fixture(scope="module")
def gap(load_benchmark):
    return load_benchmark("domain_gap")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    for seed in (300000, 300001):
        write_scene(root / f"scene_{seed}", render_scene(seed, 64, 64, num_views=3))
    return open_eval_dataset("synthetic_scenes", str(root))


def test_no_motion_rotation_error_is_the_rms_true_rotation_per_scene(gap, scenes):
    angles = {}
    for index in range(len(scenes)):
        sample = scenes[index]
        relative = se3_inverse(sample["world_from_cam"][0].double()) @ sample["world_from_cam"][1].double()
        angles.setdefault(sample["sequence"], []).append(math.degrees(float(rotation_angle(relative[:3, :3]))))
    assert len(angles) == 2 and all(len(values) == 2 for values in angles.values())
    expected = sum(math.sqrt(sum(a * a for a in values) / len(values)) for values in angles.values()) / 2
    assert gap.no_motion_rotation_error(scenes) == pytest.approx(expected, rel=1e-6)
    assert expected > 1.0  # the scenes' cameras do turn, so the check is not 0 == 0


def test_cross_view_errors_tell_the_frame_the_second_view_was_predicted_in(gap, scenes):
    sample = scenes[0]
    depth, K, poses = sample["depth"][None], sample["K"][None], sample["world_from_cam"][None]
    in_first, _ = ground_truth_points(depth, K, poses)
    in_own, _ = ground_truth_points(depth, K, torch.eye(4).expand_as(poses))
    right = gap.cross_view_errors(in_first, sample)
    no_motion = gap.cross_view_errors(in_own, sample)
    assert right[gap.IN_FIRST_FRAME] < 1e-5 < right[gap.IN_OWN_FRAME]
    assert no_motion[gap.IN_OWN_FRAME] < 1e-5 < no_motion[gap.IN_FIRST_FRAME]


def test_no_motion_oracle_error_is_the_own_frame_truth_scored_in_view_1s_frame(gap, scenes):
    expected = 0.0
    for index in range(len(scenes)):
        sample = scenes[index]
        depth, K, poses = sample["depth"][None], sample["K"][None], sample["world_from_cam"][None]
        in_own, _ = ground_truth_points(depth, K, torch.eye(4).expand_as(poses))
        expected += gap.cross_view_errors(in_own, sample)[gap.IN_FIRST_FRAME] / len(scenes)
    assert gap.no_motion_oracle_error(scenes) == pytest.approx(expected, rel=1e-6)
    assert expected > 0.01  # the cameras move, so ignoring the motion costs something


def test_pose_rows_give_both_pair_pose_methods_and_the_no_motion_rotation(gap, scenes):
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled")
    rows = gap.pose_rows(model, scenes)
    assert sorted(rows) == ["dust3r_mini, pnp", "dust3r_mini, procrustes", "no motion"]
    for method in ("pnp", "procrustes"):
        metrics = rows[f"dust3r_mini, {method}"]
        assert metrics["num_sequences"] == 2
        assert all(math.isfinite(metrics[key]) for key in gap.POSE_METRICS)
    assert rows["no motion"] == {"rpe_rot_deg": gap.no_motion_rotation_error(scenes)}
