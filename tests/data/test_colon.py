"""The synthetic colon: exact geometry (depth reprojects onto the next frame), reproducibility, parameters."""

import numpy as np
import pytest
import torch

from geoadapt.data.synthetic.colon import ColonParams, render_colon_sequence, sample_colon_params
from geoadapt.geometry import depth_to_points, project, transform_points


@pytest.fixture(scope="module")
def sequence():
    torch.manual_seed(0)
    return render_colon_sequence(seed=7, num_frames=3, height=48, width=64)


def _reproject(depth_a, K, b_from_a):
    """Pixels of view a with depth lifted, moved to view b and projected: (u, v, z) in b, each [H*W]."""
    K = torch.from_numpy(K)[None]
    points = depth_to_points(torch.from_numpy(depth_a.astype(np.float64))[None], K)
    uv, z = project(transform_points(torch.from_numpy(b_from_a)[None], points), K)
    return uv[0, ..., 0].reshape(-1).numpy(), uv[0, ..., 1].reshape(-1).numpy(), z[0].reshape(-1).numpy()


def test_outputs_have_documented_shapes_and_ranges(sequence):
    assert sequence.images.shape == (3, 48, 64, 3) and sequence.images.dtype == np.float32
    assert sequence.depth.shape == (3, 48, 64)
    assert sequence.world_from_cam.shape == (3, 4, 4) and sequence.K.shape == (3, 3, 3)
    assert 0.0 <= sequence.images.min() and sequence.images.max() <= 1.0
    assert (sequence.depth > 0).mean() > 0.99  # a closed tube: almost every ray hits the wall
    rotation = sequence.world_from_cam[:, :3, :3]
    np.testing.assert_allclose(rotation @ rotation.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (3, 3, 3)),
                               atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=1e-9)
    assert sequence.params["seed"] == 7 and sequence.params["num_frames"] == 3


def test_depth_reprojects_onto_next_frame(sequence):
    """Frame t's depth moved with the true poses lands on frame t+1's depth wherever t+1 sees that point."""
    for t in range(2):
        K = sequence.K[t]
        b_from_a = np.linalg.inv(sequence.world_from_cam[t + 1]) @ sequence.world_from_cam[t]
        u, v, z = _reproject(sequence.depth[t], K, b_from_a)
        depth_b = sequence.depth[t + 1]
        height, width = depth_b.shape
        col, row = np.round(u).astype(int), np.round(v).astype(int)
        inside = (sequence.depth[t].reshape(-1) > 0) & (z > 0) & (col >= 1) & (col < width - 1) & (row >= 1) & \
            (row < height - 1)
        # Compare only where b's depth is smooth around the landing pixel (no occlusion edge to interpolate across).
        window = np.stack([np.roll(np.roll(depth_b, dy, 0), dx, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
        smooth = (window.max(0) < 1.1 * window.min(0)) & (window.min(0) > 0)
        keep = inside.copy()
        keep[inside] = smooth[row[inside], col[inside]]
        assert keep.mean() > 0.3
        # bilinear sample of b's depth at the reprojected positions
        x, y = u[keep], v[keep]
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = x - x0, y - y0
        sampled = (depth_b[y0, x0] * (1 - fx) * (1 - fy) + depth_b[y0, x0 + 1] * fx * (1 - fy) +
                   depth_b[y0 + 1, x0] * (1 - fx) * fy + depth_b[y0 + 1, x0 + 1] * fx * fy)
        relative = (sampled - z[keep]) / z[keep]
        assert np.median(np.abs(relative)) < 2e-3
        # A point can hide behind nearer surface in b (relative < 0) but never float in front of b's surface.
        assert np.mean(relative > 0.01) < 0.01


def test_same_seed_same_sequence_and_different_seed_differs(sequence):
    again = render_colon_sequence(seed=7, num_frames=3, height=48, width=64)
    np.testing.assert_array_equal(again.images, sequence.images)
    np.testing.assert_array_equal(again.depth, sequence.depth)
    other = render_colon_sequence(seed=8, num_frames=1, height=48, width=64)
    assert not np.allclose(other.depth[0], sequence.depth[0])


def test_params_drawn_from_seed_and_overrides_checked():
    assert sample_colon_params(3, 5) == sample_colon_params(3, 5)
    assert sample_colon_params(3, 5).fov_deg != sample_colon_params(4, 5).fov_deg
    assert sample_colon_params(3, 5, fov_deg=70.0).fov_deg == 70.0
    with pytest.raises(TypeError, match="unknown colon parameter"):
        sample_colon_params(3, 5, fov=70.0)
    with pytest.raises(ValueError, match="fov_deg"):
        ColonParams(seed=0, num_frames=2, fov_deg=200.0)


def test_field_of_view_sets_focal_length():
    wide = render_colon_sequence(seed=1, num_frames=1, height=16, width=32, fov_deg=120.0)
    np.testing.assert_allclose(wide.K[0, 0, 0], 16 / np.tan(np.radians(60.0)))
    np.testing.assert_allclose(wide.K[0, :2, 2], [16.0, 8.0])
