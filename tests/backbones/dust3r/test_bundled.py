"""``pretrained="bundled"``: the dust3r_mini weights shipped as package data load strictly, are not random, see
depth and motion on held-out generic scenes (better than a constant depth and than no motion, view 2 placed in view
1's frame), with a confidence that still ranks pixels."""

import pytest
import torch

import geoadapt
from geoadapt.backbones.dust3r.presets import BUNDLED_WEIGHTS, bundled_weights_path
from geoadapt.data.synthetic import render_scene
from geoadapt.eval.evaluate import dataset_depth_cap
from geoadapt.eval.metrics import depth_metrics
from geoadapt.predict.pair_pose import relative_pose_from_pair
from geoadapt.geometry import depth_to_points, rotation_angle, se3_inverse
from geoadapt.plugins.losses.regression import regr3d_loss
from geoadapt.plugins.losses.supervised import ground_truth_points
from geoadapt.weights import CheckpointError


def test_bundled_dust3r_mini_loads_trained_weights():
    path = bundled_weights_path("dust3r_mini")
    assert path.stat().st_size <= 30 * 2**20  # the size limit for shipped weights
    bundled = geoadapt.create_backbone("dust3r_mini", pretrained="bundled")
    random = geoadapt.create_backbone("dust3r_mini")
    assert bundled.preset == "dust3r_mini" and bundled.token_grid(128, 128) == (8, 8)
    trained, fresh = dict(bundled.named_parameters()), dict(random.named_parameters())
    assert trained.keys() == fresh.keys()
    assert not torch.equal(trained["downstream_head1.dpt.head.4.weight"], fresh["downstream_head1.dpt.head.4.weight"])
    with torch.no_grad():
        output = bundled.eval()(torch.rand(1, 2, 3, 128, 128))
    assert torch.isfinite(output.points).all() and (output.conf >= 1).all()


def test_bundled_is_refused_for_presets_without_weights():
    assert "dust3r_tiny" not in BUNDLED_WEIGHTS
    with pytest.raises(CheckpointError, match="ships no bundled weights.*dust3r_mini"):
        geoadapt.create_backbone("dust3r_tiny", pretrained="bundled")


HELD_OUT_SEEDS = range(100_000, 100_008)  # the pretraining scenes used seeds 0-9999 (recipe pretrain_mini)
HELD_OUT_PAIRS = range(100_000, 100_040)  # the held-out pairs of benchmarks/domain_gap.py


@pytest.fixture(scope="module")
def bundled_on_held_out_scenes():
    """The bundled model's view-1 depth and confidence on 8 held-out generic-scene pairs, with the true depth."""
    scenes = [render_scene(seed, 128, 128, num_views=2) for seed in HELD_OUT_SEEDS]
    images = torch.stack([torch.from_numpy(scene.images).permute(0, 3, 1, 2) for scene in scenes])
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()
    with torch.no_grad():
        output = model(images)
    true_depth = torch.stack([torch.from_numpy(scene.depth[0]) for scene in scenes])
    return output.points[:, 0, ..., 2], output.conf[:, 0], true_depth


def test_bundled_depth_beats_a_constant_guess_on_held_out_generic_scenes(bundled_on_held_out_scenes):
    depth, _, true_depth = bundled_on_held_out_scenes
    cap = dataset_depth_cap("synthetic_scenes")
    model = depth_metrics(depth, true_depth, 1e-3, cap)["abs_rel"]
    constant = depth_metrics(torch.ones_like(true_depth), true_depth, 1e-3, cap)["abs_rel"]
    # The model before the matching term scored 0.72 of the constant guess here; the bundled one (stage 8) 0.58.
    assert model <= 0.62 * constant, f"bundled abs_rel {model:.3f} is not 38 % below a constant depth ({constant:.3f})"


def test_bundled_confidence_ranks_pixels_instead_of_sitting_at_its_floor(bundled_on_held_out_scenes):
    # DUSt3R's confidence is 1 + exp(x); a model whose confidence collapsed to 1 everywhere makes the
    # ColonAdapter confidence-weighted loss the plain photometric one (the first bundled model did).
    _, confidence, _ = bundled_on_held_out_scenes
    above_floor = (confidence > 1.1).double().mean().item()
    assert above_floor > 0.1, f"only {above_floor:.1%} of pixels have confidence above 1.1"


@pytest.fixture(scope="module")
def bundled_on_held_out_pairs():
    """Both orders of the bundled model on the 40 held-out pairs, with their ground truth."""
    scenes = [render_scene(seed, 128, 128, num_views=2) for seed in HELD_OUT_PAIRS]
    images = torch.stack([torch.from_numpy(scene.images).permute(0, 3, 1, 2) for scene in scenes])
    truth = {name: torch.stack([torch.from_numpy(getattr(scene, name)) for scene in scenes]).float()
             for name in ("depth", "K", "world_from_cam")}
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()
    with torch.no_grad():
        forward, reverse = model.forward_both_orders(images)
    return forward, reverse, truth


def test_bundled_turns_pairs_better_than_a_model_that_sees_no_motion(bundled_on_held_out_pairs):
    forward, reverse, truth = bundled_on_held_out_pairs
    estimate, _ = relative_pose_from_pair(forward, reverse, "procrustes")
    cam1_from_cam0 = se3_inverse(truth["world_from_cam"][:, 1]) @ truth["world_from_cam"][:, 0]
    error = rotation_angle(estimate[:, :3, :3].double() @ cam1_from_cam0[:, :3, :3].double().transpose(-1, -2))
    no_motion = rotation_angle(cam1_from_cam0[:, :3, :3].double())
    # A model without relative pose (the one before the matching term: 1.01) scores what no motion scores; the
    # bundled one (stage 8) 0.64, stage 7 0.69.
    ratio = float(error.mean() / no_motion.mean())
    assert ratio < 0.67, f"mean rotation error is {ratio:.2f} of no motion's"


def test_bundled_puts_view_2_in_view_1s_frame(bundled_on_held_out_pairs):
    forward, _, truth = bundled_on_held_out_pairs
    in_first, valid = ground_truth_points(truth["depth"], truth["K"], truth["world_from_cam"])
    in_own = in_first.clone()
    in_own[:, 1] = depth_to_points(truth["depth"][:, 1], truth["K"][:, 1])
    to_first = float(regr3d_loss(forward.points, in_first, valid)[1]["regr3d_2"])
    to_own = float(regr3d_loss(forward.points, in_own, valid)[1]["regr3d_2"])
    # A model that predicts each view's depth alone is closer to view 2's own frame.
    assert to_first < to_own, f"view 2's map is {to_first:.4f} from its truth, {to_own:.4f} from its own frame"
