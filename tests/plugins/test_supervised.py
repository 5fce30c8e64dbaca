"""``SupervisedObjective``: DUSt3R's regression with the optional cross-attention matching term."""

import pytest
import torch

import geoadapt
from geoadapt.geometry import se3_inverse
from geoadapt.plugins.losses.supervised import ground_truth_points, pair_correspondences
from geoadapt.plugins.objectives import SupervisedObjective


def _batch(plane_pair):
    pair = plane_pair()
    return {"images": torch.stack([pair.image0, pair.image1], 1),
            "depth": torch.stack([pair.depth0, pair.depth1], 1),
            "K": torch.stack([pair.K, pair.K], 1),
            "world_from_cam": torch.stack([torch.eye(4)[None], se3_inverse(pair.cam1_from_cam0)], 1)}


def test_pair_correspondences_follow_the_true_motion(plane_pair):
    batch = _batch(plane_pair)
    points, valid = ground_truth_points(batch["depth"], batch["K"], batch["world_from_cam"])
    (first, first_coverage), (second, second_coverage) = pair_correspondences(batch, points, valid, 8)
    assert first.shape[-1] == first.shape[-2] == (batch["images"].shape[-1] // 8) ** 2
    assert float(first_coverage.mean()) > 0.5 and float(second_coverage.mean()) > 0.5
    # each direction undoes the other where both are sharp: token a -> b in the first means b -> a in the second
    sharp = (first.max(-1).values > 0.99) & (first_coverage > 0.99)
    for token in sharp[0].nonzero()[:, 0].tolist():
        match = int(first[0, token].argmax())
        if float(second_coverage[0, match]) > 0.99 and float(second[0, match].max()) > 0.99:
            assert int(second[0, match].argmax()) == token


def test_matching_term_adds_to_the_regression_and_reaches_both_decoders(plane_pair):
    torch.manual_seed(0)
    backbone = geoadapt.create_backbone("dust3r_tiny")
    batch = _batch(plane_pair)
    with torch.no_grad():
        base, base_terms = SupervisedObjective()(batch, backbone, "main")
        loss, terms = SupervisedObjective(match_weight=0.5)(batch, backbone, "main")
    assert "match" not in base_terms
    assert float(loss) == pytest.approx(float(base) + 0.5 * float(terms["match"]), rel=1e-5)
    loss, _ = SupervisedObjective(match_weight=0.5)(batch, backbone, "main")
    loss.backward()
    for decoder in ("dec_blocks", "dec_blocks2"):
        grad = getattr(backbone, decoder)[0].cross_attn.projq.weight.grad
        assert grad is not None and grad.abs().sum() > 0
    assert not backbone.dec_blocks[0].cross_attn._forward_hooks


def test_matching_term_names_what_does_not_fit(plane_pair):
    batch = _batch(plane_pair)
    with pytest.raises(TypeError, match="objective.match_weight needs a DUSt3R-family pair model"):
        SupervisedObjective(match_weight=1.0)(batch, geoadapt.create_backbone("vggt_tiny"), "main")
    with pytest.raises(ValueError, match="match_weight"):
        SupervisedObjective(match_weight=-1.0)
