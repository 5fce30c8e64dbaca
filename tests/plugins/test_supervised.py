"""``SupervisedObjective``'s auxiliary relative-pose term: the loss, the head and the one-pass output."""

import pytest
import torch

import geoadapt
from geoadapt.geometry import matrix_to_axis_angle, se3_inverse
from geoadapt.plugins.losses import SupervisedObjective
from geoadapt.plugins.losses.supervised import ground_truth_points, relative_pose_loss


def _batch(plane_pair):
    pair = plane_pair()
    return {"images": torch.stack([pair.image0, pair.image1], 1),
            "depth": torch.stack([pair.depth0, pair.depth1], 1),
            "K": torch.stack([pair.K, pair.K], 1),
            "world_from_cam": torch.stack([torch.eye(4)[None], se3_inverse(pair.cam1_from_cam0)], 1)}


def test_relative_pose_loss_is_zero_at_the_true_scale_free_pose(plane_pair):
    batch = _batch(plane_pair)
    points, valid = ground_truth_points(batch["depth"], batch["K"], batch["world_from_cam"])
    view0_from_view1 = se3_inverse(batch["world_from_cam"][:, 0]) @ batch["world_from_cam"][:, 1]
    mean_distance = points.norm(dim=-1)[valid].mean()
    truth = torch.cat([matrix_to_axis_angle(view0_from_view1[:, :3, :3]),
                       view0_from_view1[:, :3, 3] / mean_distance], 1)
    loss, terms = relative_pose_loss(truth, batch["world_from_cam"], points, valid)
    assert float(loss) == pytest.approx(0.0, abs=1e-5)
    off, _ = relative_pose_loss(truth + torch.tensor([[0.0, 0.05, 0.0, 0.1, 0.0, 0.0]]), batch["world_from_cam"],
                                points, valid)
    assert float(off) > 0.1
    # the same motion in a scene twice as large gives the same scale-free target
    doubled = batch["world_from_cam"].clone()
    doubled[..., :3, 3] *= 2
    again, _ = relative_pose_loss(truth, doubled, points * 2, valid)
    assert float(again) == pytest.approx(0.0, abs=1e-5)
    assert set(terms) == {"pose_rotation", "pose_translation"}


def test_pose_term_trains_a_head_and_the_decoders_from_the_same_pass(plane_pair):
    torch.manual_seed(0)
    backbone = geoadapt.create_backbone("dust3r_tiny")
    batch = _batch(plane_pair)
    plain = SupervisedObjective()
    assert plain.pose_head is None
    objective = SupervisedObjective(relative_pose_weight=1.0, decoder_dim=64)
    head = {id(p) for p in objective.pose_head.parameters()}
    assert head <= {id(p) for p in objective.parameter_groups(backbone)["main"]}
    with torch.no_grad():
        output, tokens = objective._output_and_pose_tokens(batch["images"], backbone)
        torch.testing.assert_close(output.points, backbone(batch["images"]).points)
    assert tokens.shape[0] == 1 and tokens.shape[-1] == 64
    with torch.no_grad():
        loss, terms = objective(batch, backbone, "main")
        base, _ = plain(batch, backbone, "main")
    assert float(loss) == pytest.approx(float(base) + float(terms["pose_rotation"] + terms["pose_translation"]),
                                        rel=1e-5)
    # the pose term alone reaches the head and the second decoder's cross-attention
    _, tokens = objective._output_and_pose_tokens(batch["images"], backbone)
    points, valid = ground_truth_points(batch["depth"], batch["K"], batch["world_from_cam"])
    relative_pose_loss(objective.pose_head(tokens.mean(1)), batch["world_from_cam"], points, valid)[0].backward()
    assert all(p.grad is not None for p in objective.pose_head.parameters())
    cross = [p for name, p in backbone.named_parameters() if name.startswith("dec_blocks2") and "cross_attn" in name]
    assert cross and all(p.grad is not None and p.grad.abs().sum() > 0 for p in cross)
    assert all(p.grad is None for name, p in backbone.named_parameters() if name.startswith("downstream_head"))

def test_pose_term_names_what_does_not_fit(plane_pair):
    batch = _batch(plane_pair)
    backbone = geoadapt.create_backbone("dust3r_tiny")
    with pytest.raises(ValueError, match="objective.decoder_dim is 128"):
        SupervisedObjective(relative_pose_weight=1.0)(batch, backbone, "main")
    with pytest.raises(TypeError, match="decode_pair"):
        SupervisedObjective(relative_pose_weight=1.0)(batch, lambda images: None, "main")
    with pytest.raises(ValueError, match="relative_pose_weight"):
        SupervisedObjective(relative_pose_weight=-1.0)
