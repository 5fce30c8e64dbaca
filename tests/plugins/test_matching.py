"""Cross-attention matching: true token correspondences, the attention loss, and the hooks that record its inputs."""

import math

import pytest
import torch

import geoadapt
from geoadapt.geometry import depth_to_points, intrinsics_from_focal
from geoadapt.plugins.losses.matching import (
    attention_matching_loss,
    capture_cross_attention,
    matching_terms,
    token_correspondences,
)


def _plane(depth: float = 2.0, size: int = 32, focal: float = 32.0):
    K = intrinsics_from_focal(torch.tensor([focal]), size, size)
    points = depth_to_points(torch.full((1, size, size), depth), K)
    return points, K


def test_a_view_matches_itself_token_for_token():
    points, K = _plane()
    targets, coverage = token_correspondences(points, torch.ones(1, 32, 32, dtype=torch.bool),
                                              points[..., 2].clone(), K, patch_size=8)
    torch.testing.assert_close(targets[0], torch.eye(16))
    torch.testing.assert_close(coverage, torch.ones(1, 16))


def test_a_shift_of_one_token_moves_every_match_one_column():
    points, K = _plane(depth=2.0, focal=32.0)
    # moving the points 8 px to the right at depth 2 with focal 32: x += 8 * 2 / 32
    moved = points + torch.tensor([0.5, 0.0, 0.0])
    targets, coverage = token_correspondences(moved, torch.ones(1, 32, 32, dtype=torch.bool),
                                              points[..., 2].clone(), K, patch_size=8)
    for token in range(16):
        row, column = divmod(token, 4)
        if column < 3:
            assert targets[0, token].argmax() == token + 1 and float(targets[0, token].max()) == 1.0
        else:  # lands outside the other image
            assert float(coverage[0, token]) == 0.0 and float(targets[0, token].sum()) == 0.0


def test_occluded_landings_do_not_count():
    points, K = _plane(depth=2.0)
    nearer = torch.full((1, 32, 32), 1.0)  # the other view sees a surface in front of these points
    targets, coverage = token_correspondences(points, torch.ones(1, 32, 32, dtype=torch.bool), nearer, K, 8)
    assert float(coverage.sum()) == 0.0 and float(targets.sum()) == 0.0
    invalid = torch.zeros(1, 32, 32, dtype=torch.bool)
    assert float(token_correspondences(points, invalid, points[..., 2].clone(), K, 8)[1].sum()) == 0.0


def test_matching_loss_is_small_at_the_true_match_and_log_m_when_uniform():
    targets = torch.eye(16)[None]
    coverage = torch.ones(1, 16)
    sharp, accuracy = attention_matching_loss(20.0 * targets, targets, coverage)
    assert float(sharp) < 1e-6 and float(accuracy) == 1.0
    uniform, accuracy = attention_matching_loss(torch.zeros(1, 16, 16), targets, coverage)
    assert float(uniform) == pytest.approx(math.log(16))
    wrong = 20.0 * targets.roll(1, dims=-1)
    assert float(attention_matching_loss(wrong, targets, coverage)[1]) == 0.0
    # tokens whose visible share is below min_coverage are left out
    low = torch.full((1, 16), 0.1)
    assert float(attention_matching_loss(wrong, targets, low)[0]) == 0.0


def test_attention_logits_are_what_cross_attention_attends_with():
    torch.manual_seed(0)
    model = geoadapt.create_backbone("dust3r_tiny").eval()
    with capture_cross_attention([model.dec_blocks, model.dec_blocks2]) as records:
        model(torch.rand(1, 2, 3, 64, 64))
    assert [len(store) for store in records] == [len(model.dec_blocks), len(model.dec_blocks2)]
    module, (query, context, query_grid, context_grid) = records[1][0]
    assert module is model.dec_blocks2[0].cross_attn
    weights = module.attention_logits(query, context, query_grid, context_grid).softmax(-1)
    values = module.projv(context).unflatten(-1, (module.num_heads, -1)).transpose(1, 2)
    expected = module.proj((weights @ values).transpose(1, 2).flatten(2))
    torch.testing.assert_close(expected, module(query, context, query_grid, context_grid), atol=1e-5, rtol=1e-5)
    # the hooks are gone afterwards
    assert not model.dec_blocks2[0].cross_attn._forward_hooks


def test_matching_terms_average_every_block_and_report_accuracy():
    torch.manual_seed(0)
    model = geoadapt.create_backbone("dust3r_tiny")
    with capture_cross_attention([model.dec_blocks, model.dec_blocks2]) as records:
        model(torch.rand(1, 2, 3, 64, 64))
    identity = (torch.eye(16)[None], torch.ones(1, 16))
    loss, terms = matching_terms(records, [identity, identity])
    assert set(terms) == {"match", "match_accuracy"} and 0.0 <= float(terms["match_accuracy"]) <= 1.0
    loss.backward()
    assert model.dec_blocks2[0].cross_attn.projq.weight.grad.abs().sum() > 0
    assert model.dec_blocks[0].cross_attn.projk.weight.grad.abs().sum() > 0
