"""Resizing, cropping, flipping and relighting keep K, depth and poses consistent with the images."""

import numpy as np
import pytest
import torch

from geoadapt.data.synthetic.scenes import _Scene, render_scene, sample_scene_params
from geoadapt.data.transforms import crop_snippet, fit_snippet, hflip_snippet, relight_snippet, resize_snippet


def _sample(scene):
    return {"images": torch.from_numpy(scene.images).permute(0, 3, 1, 2), "K": torch.from_numpy(scene.K),
            "depth": torch.from_numpy(scene.depth), "world_from_cam": torch.from_numpy(scene.world_from_cam)}


def _reprojection_error(sample, tolerance=0.01):
    """(fraction of view 0's points that land more than ``tolerance`` in front of view 1's surface, fraction landing inside
    view 1): exact geometry has none in front (hidden points land behind, which is allowed)."""
    depth, K, poses = (sample[k].double().numpy() for k in ("depth", "K", "world_from_cam"))
    height, width = depth.shape[1:]
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    z = depth[0]
    points = np.stack([(u - K[0, 0, 2]) / K[0, 0, 0] * z, (v - K[0, 1, 2]) / K[0, 1, 1] * z, z], -1).reshape(-1, 3)
    one_from_zero = np.linalg.inv(poses[1]) @ poses[0]
    moved = points @ one_from_zero[:3, :3].T + one_from_zero[:3, 3]
    x = K[1, 0, 0] * moved[:, 0] / moved[:, 2] + K[1, 0, 2]
    y = K[1, 1, 1] * moved[:, 1] / moved[:, 2] + K[1, 1, 2]
    inside = (x >= 0) & (x < width - 1) & (y >= 0) & (y < height - 1) & (moved[:, 2] > 0)
    x0, y0 = np.floor(x[inside]).astype(int), np.floor(y[inside]).astype(int)
    corners = np.stack([depth[1][y0, x0], depth[1][y0, x0 + 1], depth[1][y0 + 1, x0], depth[1][y0 + 1, x0 + 1]])
    fx, fy = x[inside] - x0, y[inside] - y0
    sampled = (corners[0] * (1 - fx) * (1 - fy) + corners[1] * fx * (1 - fy) + corners[2] * (1 - fx) * fy +
               corners[3] * fx * fy)
    smooth = corners.max(0) < 1.05 * corners.min(0)
    in_front = sampled[smooth] > (1 + tolerance) * moved[inside, 2][smooth]
    return in_front.mean(), inside.mean()


@pytest.fixture(scope="module")
def pair():
    return _sample(render_scene(seed=3, height=48, width=64, num_views=2, baseline=0.3))


def test_flip_keeps_pose_consistency(pair):
    error, overlap = _reprojection_error(pair)
    assert overlap > 0.3 and error < 0.01
    flipped = hflip_snippet(pair)
    assert torch.equal(flipped["images"], pair["images"].flip(-1))
    assert flipped["K"][0, 0, 2] == 64 - 1 - pair["K"][0, 0, 2]
    assert torch.allclose(torch.det(flipped["world_from_cam"][:, :3, :3]), torch.ones(2, dtype=torch.float64))
    flipped_error, _ = _reprojection_error(flipped)
    assert flipped_error < 0.01
    # Without mirroring the poses the flipped frames would no longer agree.
    wrong = dict(flipped, world_from_cam=pair["world_from_cam"])
    assert _reprojection_error(wrong)[0] > 0.05


def test_crop_shifts_the_principal_point(pair):
    cropped = crop_snippet(pair, 5, 7, 30, 40)
    assert cropped["images"].shape[-2:] == (30, 40) and cropped["depth"].shape[-2:] == (30, 40)
    assert torch.allclose(cropped["K"][:, :2, 2], pair["K"][:, :2, 2] - torch.tensor([7.0, 5.0], dtype=torch.float64))
    assert _reprojection_error(cropped)[0] < 0.01
    with pytest.raises(ValueError, match="does not fit"):
        crop_snippet(pair, 40, 0, 30, 40)


def test_resized_K_matches_a_render_at_the_new_size():
    """Half-size K from resize_snippet renders exactly what area-averaging the full-size render gives."""
    params = sample_scene_params(5, 1)
    scene = _Scene(params)
    full = render_scene(seed=5, height=48, width=64, num_views=1)
    sample = _sample(full)
    half = resize_snippet(sample, 24, 32)
    _, depth_direct = scene.render(full.world_from_cam[0], half["K"][0].numpy(), 24, 32)
    # Inverse depth of a plane is affine in the pixel coordinates: its 2x2 mean is its value at the block centre.
    inverse = torch.nn.functional.avg_pool2d(1 / sample["depth"][:1, None], 2)[0, 0].numpy()
    blocks = sample["depth"][0].unfold(0, 2, 2).unfold(1, 2, 2).reshape(24, 32, 4)
    planar = (blocks.max(-1).values < 1.1 * blocks.min(-1).values).numpy()  # mostly one surface per block
    assert planar.mean() > 0.5
    relative = np.abs(depth_direct[planar] * inverse[planar] - 1)
    assert np.median(relative) < 1e-4 and np.mean(relative < 1e-3) > 0.95
    assert half["images"].shape[-2:] == (24, 32) and half["depth"].shape[-2:] == (24, 32)


def test_fit_keeps_aspect_and_crops_to_patches(pair):
    fitted = fit_snippet(pair, (32, 32))
    assert fitted["images"].shape[-2:] == (32, 32)
    # 48x64 scaled by 2/3 to 32x43 (aspect kept), then centre-cropped: the same focal length on both axes.
    assert torch.allclose(fitted["K"][:, 0, 0], fitted["K"][:, 1, 1], rtol=1 / 32)  # up to rounding 42.7 -> 43
    squashed = fit_snippet(pair, (32, 32), keep_aspect=False)
    assert torch.allclose(squashed["K"][:, 0, 0] / squashed["K"][:, 1, 1], torch.tensor(0.75, dtype=torch.float64))
    long_side = fit_snippet(pair, 40, patch_size=8)
    assert long_side["images"].shape[-2:] == (24, 40)  # 30x40 cropped to multiples of 8
    # Nearest-neighbour depth at a non-integer scale comes from up to half a source pixel away.
    assert _reprojection_error(long_side, tolerance=0.05)[0] < 0.01


def test_relight_changes_only_the_images_each_frame_its_own_field(pair):
    generator = torch.Generator().manual_seed(0)
    relit = relight_snippet(pair, generator=generator)
    for key in ("K", "depth", "world_from_cam"):
        assert torch.equal(relit[key], pair[key])
    assert relit["images"].shape == pair["images"].shape and 0 <= relit["images"].min() <= relit["images"].max() <= 1
    gain = relit["images"] / pair["images"].clamp_min(1e-3)
    unclipped = (relit["images"] < 1) & (pair["images"] > 0.05)
    assert not torch.allclose(gain[0][unclipped[0]].mean(), gain[1][unclipped[1]].mean(), rtol=0.02)
    assert torch.equal(relight_snippet(pair, strength=0.0)["images"], pair["images"].clamp(0, 1))


def test_relight_is_as_often_darker_as_brighter_at_the_centre():
    """Over many fields the centre is brighter than the border as often as darker: brightness says nothing of depth."""
    flat = {"images": torch.full((400, 3, 32, 32), 0.25)}
    images = relight_snippet(flat, generator=torch.Generator().manual_seed(1))["images"].mean(1)
    centre, border = images[:, 12:20, 12:20].mean((1, 2)), torch.cat([images[:, :4], images[:, -4:]], 1).mean((1, 2))
    brighter = (centre > border).float().mean()
    assert 0.4 < brighter < 0.6
    assert (centre / border).log().abs().mean() > 0.3  # and the fields are strong, not a flicker
