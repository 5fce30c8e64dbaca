"""``benchmarks/attention_pose.py``: token matches from attention scores, the robust fit, and one pair's errors."""

import math

import torch

import geoadapt
from geoadapt.data.synthetic import render_scene
from geoadapt.geometry import similarity_matrix


def test_points_at_pixel_centres_returns_those_pixels(load_benchmark):
    attention_pose = load_benchmark("attention_pose")
    points = torch.rand(6, 8, 3, dtype=torch.float64)
    pixels = torch.tensor([[0.0, 0.0], [7.0, 5.0], [3.0, 2.0]], dtype=torch.float64)
    expected = torch.stack([points[0, 0], points[5, 7], points[2, 3]])
    assert torch.allclose(attention_pose.points_at(points, pixels), expected)


def test_token_matches_finds_the_peak_and_refines_towards_its_neighbour(load_benchmark):
    attention_pose = load_benchmark("attention_pose")
    logits = torch.full((4, 4), -30.0)
    logits[0, 3] = 10.0                     # query token 0 (row 0, column 0) -> key token 3 (row 1, column 1)
    logits[1, 3], logits[1, 2] = 10.0, 10.0  # query 1: keys 3 and 2 tie -> half way between their centres
    query, key, peak = attention_pose.token_matches(logits, (2, 2), patch=16, refine=True)
    assert torch.allclose(query[0], torch.tensor([7.5, 7.5], dtype=torch.float64))
    assert torch.allclose(key[0], torch.tensor([23.5, 23.5], dtype=torch.float64))
    assert torch.allclose(key[1], torch.tensor([15.5, 23.5], dtype=torch.float64))
    assert math.isclose(float(peak[0]), 1.0, abs_tol=1e-6) and math.isclose(float(peak[1]), 0.5, abs_tol=1e-6)
    _, best_key, _ = attention_pose.token_matches(logits, (2, 2), patch=16, refine=False)
    assert float(best_key[1, 0]) in (7.5, 23.5)  # without refinement one of the two tied centres


def test_robust_similarity_recovers_the_motion_despite_outliers(load_benchmark):
    attention_pose = load_benchmark("attention_pose")
    torch.manual_seed(0)
    angle = torch.tensor(0.3, dtype=torch.float64)
    rotation = torch.tensor([[angle.cos(), -angle.sin(), 0], [angle.sin(), angle.cos(), 0], [0, 0, 1]],
                            dtype=torch.float64)
    truth = similarity_matrix(torch.tensor([1.7], dtype=torch.float64), rotation[None],
                              torch.tensor([[0.5, -1.0, 2.0]], dtype=torch.float64))[0]
    source = torch.randn(60, 3, dtype=torch.float64)
    target = source @ truth[:3, :3].T + truth[:3, 3]
    target[:8] += 5.0 * torch.randn(8, 3, dtype=torch.float64)  # wrong matches
    fitted = attention_pose.robust_similarity(source, target, torch.ones(60, dtype=torch.float64))
    assert torch.allclose(fitted, truth, atol=1e-6)


def test_pair_rotation_errors_reports_every_method_in_degrees(load_benchmark):
    attention_pose = load_benchmark("attention_pose")
    scene = render_scene(seed=3, height=64, width=64, num_views=2)
    sample = {"images": torch.from_numpy(scene.images).permute(0, 3, 1, 2).float(),
              "world_from_cam": torch.from_numpy(scene.world_from_cam)}
    model = geoadapt.create_backbone("dust3r_tiny").eval()
    errors = attention_pose.pair_rotation_errors(model, sample)
    assert {"no motion", "procrustes"} <= set(errors) and len(errors) == 6
    assert all(0.0 <= value <= 180.0 for value in errors.values())
    assert errors["no motion"] > 0.1  # the scene's views do turn
