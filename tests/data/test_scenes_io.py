"""Generic scenes: exact geometry in every layout, write/read-back, on-the-fly dataset, bad input."""

import json

import numpy as np
import pytest
import torch

from geoadapt.data import DataFormatError
from geoadapt.data.scenes_io import SCENE_DEPTH_SCALE_MM, read_synthetic_scenes, write_scene
from geoadapt.data.synthetic import LAYOUTS, SyntheticSceneDataset, render_scene, sample_scene_params
from geoadapt.registry import DATASETS


def _seed_with_layout(layout: str) -> int:
    return next(seed for seed in range(100) if sample_scene_params(seed, layouts=LAYOUTS).layout == layout)


@pytest.fixture(scope="module")
def scene():
    return render_scene(seed=11, height=24, width=32, num_views=3)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_views_overlap_and_depth_is_exact(layout):
    """Pixels of view 0 moved into view 1 with the true poses land on view 1's surface (exact planes/spheres)."""
    scene = render_scene(seed=_seed_with_layout(layout), height=24, width=32, num_views=3, layouts=LAYOUTS)
    K = scene.K[0]
    v, u = np.mgrid[0:24, 0:32].astype(np.float64)
    z = scene.depth[0].astype(np.float64)
    points = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3)
    one_from_zero = np.linalg.inv(scene.world_from_cam[1]) @ scene.world_from_cam[0]
    moved = points @ one_from_zero[:3, :3].T + one_from_zero[:3, 3]
    col = np.round(K[0, 0] * moved[:, 0] / moved[:, 2] + K[0, 2]).astype(int)
    row = np.round(K[1, 1] * moved[:, 1] / moved[:, 2] + K[1, 2]).astype(int)
    inside = (col >= 0) & (col < 32) & (row >= 0) & (row < 24) & (moved[:, 2] > 0)
    assert inside.mean() > 0.3  # the views overlap
    relative = (scene.depth[1][row[inside], col[inside]] - moved[inside, 2]) / moved[inside, 2]
    assert np.mean(np.abs(relative) < 0.05) > 0.6  # the rest: rounding to a pixel at oblique surfaces, occlusion
    assert scene.depth.min() > 0 and 0 <= scene.images.min() and scene.images.max() <= 1


def test_layouts_are_drawn_on_their_own_stream_so_rooms_stay_the_same():
    drawn = [sample_scene_params(seed, layouts=LAYOUTS) for seed in range(60)]
    assert {params.layout for params in drawn} == set(LAYOUTS)
    for seed, params in enumerate(drawn):
        if params.layout == "room":
            assert params == sample_scene_params(seed)  # the default allows rooms only
    with pytest.raises(ValueError, match="layouts"):
        sample_scene_params(0, layouts=("cave",))


def test_a_tunnel_is_a_round_pipe_seen_moving_forward():
    seed = _seed_with_layout("tunnel")
    scene = render_scene(seed, 32, 32, num_views=3, layouts=LAYOUTS)
    radius = scene.params["room_size"][0] / 2
    K, pose = scene.K[0], scene.world_from_cam[0]
    v, u = np.mgrid[0:32, 0:32].astype(np.float64)
    z = scene.depth[0].astype(np.float64)
    points = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3)
    world = points @ pose[:3, :3].T + pose[:3, 3]
    from_axis = np.hypot(world[:, 0], world[:, 1] - radius)
    assert np.mean(np.abs(from_axis - radius) < 1e-3 * radius) > 0.3  # most of the view is the pipe's wall
    assert np.all(from_axis < radius * 1.001)  # nothing is seen beyond it
    steps = np.diff(scene.world_from_cam[:, :3, 3], axis=0)
    ahead = np.einsum("vi,vi->v", steps / np.linalg.norm(steps, axis=-1, keepdims=True),
                      scene.world_from_cam[:-1, :3, 2])
    assert np.all(ahead > 0.8)  # each step is along the viewing direction


def _rank(values: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(values))


def test_corridor_and_tunnel_brightness_says_nothing_of_depth():
    """Lamps along the whole length: far is as often darker as brighter (one lamp ahead made far brighter)."""
    correlations = []
    for seed in range(40):
        if sample_scene_params(seed, layouts=LAYOUTS).layout == "room":
            continue
        scene = render_scene(seed, 24, 24, num_views=1, layouts=LAYOUTS)
        brightness, depth = scene.images[0].mean(-1).ravel(), scene.depth[0].ravel()
        correlations.append(np.corrcoef(_rank(brightness), _rank(depth))[0, 1])
    assert len(correlations) > 15
    assert abs(np.mean(correlations)) < 0.1
    assert 0.3 < np.mean(np.array(correlations) > 0) < 0.7


def test_baseline_range_scales_the_camera_step_and_keeps_the_scene():
    default, wide = sample_scene_params(5, 3), sample_scene_params(5, 3, baseline_range=(0.2, 0.8))
    assert 0.1 <= default.baseline <= 0.4
    assert wide.baseline == pytest.approx(2 * default.baseline)  # the same draw, mapped to the new range
    assert (wide.room_size, wide.fov_deg, wide.num_boxes) == (default.room_size, default.fov_deg, default.num_boxes)
    steps = {}
    for name, low_high in (("default", (0.1, 0.4)), ("wide", (0.2, 0.8))):
        poses = render_scene(seed=5, height=8, width=8, num_views=3, baseline_range=low_high).world_from_cam
        steps[name] = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=-1)
    assert np.all(steps["wide"] > steps["default"])
    with pytest.raises(ValueError, match="baseline_range"):
        sample_scene_params(5, 3, baseline_range=(0.5, 0.2))


def test_write_then_read_back(tmp_path, scene):
    write_scene(tmp_path / "scene_00000", scene)
    (sequence,) = read_synthetic_scenes(tmp_path)
    np.testing.assert_allclose(sequence.world_from_cam, scene.world_from_cam)
    np.testing.assert_allclose(sequence.K, scene.K)
    image, depth = sequence.load(2)
    np.testing.assert_allclose(depth, scene.depth[2], atol=SCENE_DEPTH_SCALE_MM / 2 + 1e-3)
    np.testing.assert_allclose(image, scene.images[2], atol=0.5 / 255 + 1e-6)
    assert sequence.metadata["seed"] == 11
    dataset = DATASETS.get("synthetic_scenes").open(tmp_path, offsets=(0, 1))
    assert len(dataset) == 2 and dataset[0]["depth"].shape == (2, 24, 32)


def test_bad_pose_in_scene_json_is_named(tmp_path, scene):
    path = write_scene(tmp_path / "scene_00000", scene)
    meta = json.loads(path.read_text())
    meta["views"][1]["world_from_cam"][3] = [0, 0, 1, 1]
    path.write_text(json.dumps(meta))
    with pytest.raises(DataFormatError, match=r"views\[1\].world_from_cam"):
        read_synthetic_scenes(tmp_path)


def test_on_the_fly_dataset_is_reproducible():
    dataset = SyntheticSceneDataset(num_scenes=2, height=16, width=16, seed=4)
    first, again = dataset[1], SyntheticSceneDataset(num_scenes=2, height=16, width=16, seed=4)[1]
    assert first["images"].shape == (2, 3, 16, 16) and first["offsets"].tolist() == [0, 1]
    assert torch.equal(first["images"], again["images"]) and torch.equal(first["depth"], again["depth"])
    assert not torch.equal(dataset[0]["depth"], first["depth"])
