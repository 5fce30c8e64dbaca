"""``benchmarks/domain_gap.py``: the pose rows and the cross-view check, on a few rendered generic scenes."""

import json
import math

import pytest
import torch

import geoadapt
from geoadapt.data.scenes_io import write_scene
from geoadapt.data.synthetic import render_scene
from geoadapt.eval.baselines import no_motion_rotation_error
from geoadapt.eval.evaluate import open_eval_dataset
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
    rows = gap.pose_rows(model, scenes, name="bundled")
    assert sorted(rows) == ["bundled, pnp", "bundled, procrustes", "no motion"]
    for method in ("pnp", "procrustes"):
        metrics = rows[f"bundled, {method}"]
        assert metrics["num_sequences"] == 2
        assert all(math.isfinite(metrics[key]) for key in gap.POSE_METRICS)
    assert rows["no motion"] == {"rpe_rot_deg": no_motion_rotation_error(scenes)}


def test_main_scores_the_model_not_the_constant_baseline(gap, tmp_path, monkeypatch):
    """The whole script on a small set: every row after the depth table is the model's (the confidence, the pose
    rows and the cross-view check), named after it; the constant-depth baseline appears only in the depth table."""
    from geoadapt.data import write_simcol_sequence
    from geoadapt.data.synthetic import render_colon_sequence

    for seed in (300000, 300001):
        write_scene(tmp_path / "scenes" / f"scene_{seed}", render_scene(seed, 64, 64, num_views=3))
    sequence = render_colon_sequence(1, 4, 64, 64)
    write_simcol_sequence(tmp_path / "colon" / "SyntheticColon_S1", "S1", sequence.images, sequence.depth,
                          sequence.world_from_cam, sequence.K[0])
    out = tmp_path / "gap.json"
    monkeypatch.setattr("sys.argv", ["domain_gap.py", "--scenes", str(tmp_path / "scenes"), "--colon",
                                     str(tmp_path / "colon"), "--pose-scenes", str(tmp_path / "scenes"),
                                     "--out", str(out)])
    gap.main()
    results = json.loads(out.read_text())
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled")
    expected = gap.confidence_stats(model, open_eval_dataset("synthetic_scenes", str(tmp_path / "scenes")))
    assert results["generic scenes (held out) / dust3r_mini confidence"] == pytest.approx(expected)
    assert expected["mean_log_conf"] > 0.1  # the constant baseline's confidence is 1: log C = 0
    pose = results["generic scenes (held out) / pose / dust3r_mini, procrustes"]
    assert all(math.isfinite(pose[key]) for key in gap.POSE_METRICS)
    assert "generic scenes (held out) / constant depth" in results
    per_sequence = results["synthetic colon / dust3r_mini per sequence"]
    assert list(per_sequence) == list(results["synthetic colon / constant depth per sequence"]) == ["S1"]
    assert per_sequence["S1"]["abs_rel"] == pytest.approx(results["synthetic colon / dust3r_mini"]["abs_rel"])
    assert not [key for key in results if "constant depth" in key and "pose" in key]


def test_sequence_spread_counts_the_sequences_where_the_model_beats_the_constant(gap):
    model = {"S10": {"abs_rel": 0.3}, "S1": {"abs_rel": 0.2}, "S2": {"abs_rel": 0.45}}
    constant = {"S10": {"abs_rel": 0.3}, "S1": {"abs_rel": 0.4}, "S2": {"abs_rel": 0.3}}
    line = gap.sequence_spread(model, constant)
    assert "S1 0.50, S2 1.50, S10 1.00" in line and line.endswith("lower on 1 of 3")
