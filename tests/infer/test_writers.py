import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geoadapt.infer.writers import PlyWriter, read_ply, read_tum, write_depth_png, write_ply, write_trajectory_plot, write_tum


def test_ply_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3)).astype(np.float32)
    colors = rng.integers(0, 256, size=(50, 3)).astype(np.uint8)
    write_ply(tmp_path / "cloud.ply", points, colors)
    read_points, read_colors = read_ply(tmp_path / "cloud.ply")
    np.testing.assert_array_equal(read_points, points)
    np.testing.assert_array_equal(read_colors, colors)
    write_ply(tmp_path / "plain.ply", points)
    assert read_ply(tmp_path / "plain.ply")[1] is None


def test_ply_rejects_bad_shapes(tmp_path):
    with pytest.raises(ValueError, match=r"points must have shape \[N, 3\]"):
        write_ply(tmp_path / "x.ply", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="colors must have the shape"):
        write_ply(tmp_path / "x.ply", np.zeros((4, 3)), np.zeros((3, 3)))


def test_tum_round_trip(tmp_path):
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, :3] = Rotation.random(5, random_state=1).as_matrix()
    poses[:, :3, 3] = np.arange(15).reshape(5, 3)
    write_tum(tmp_path / "poses.txt", np.arange(5) * 0.1, poses)
    line = (tmp_path / "poses.txt").read_text().splitlines()[1].split()
    assert len(line) == 8 and float(line[0]) == pytest.approx(0.1)
    stamps, read_poses = read_tum(tmp_path / "poses.txt")
    np.testing.assert_allclose(read_poses, poses, atol=1e-7)
    np.testing.assert_allclose(stamps, np.arange(5) * 0.1)


def test_depth_png_and_plot(tmp_path):
    depth = np.linspace(1, 10, 12 * 16).reshape(12, 16)
    depth[0, 0] = 0
    write_depth_png(tmp_path / "depth.png", depth)
    image = cv2.imread(str(tmp_path / "depth.png"))
    assert image.shape == (12, 16, 3)
    assert image[0, 0].sum() == 0                      # invalid pixel stays black
    assert image[0, 1].sum() > image[-1, -1].sum()     # near is brighter than far
    write_trajectory_plot(tmp_path / "traj.png", np.cumsum(np.ones((6, 3)), axis=0))
    assert cv2.imread(str(tmp_path / "traj.png")) is not None


def test_ply_written_in_chunks_checks_the_announced_count(tmp_path):
    points = np.arange(18, dtype=np.float32).reshape(6, 3)
    colors = np.full((6, 3), 7, np.uint8)
    with PlyWriter(tmp_path / "chunks.ply", 6) as ply:
        ply.add(points[:2], colors[:2])
        ply.add(points[2:], colors[2:])
    read_points, read_colors = read_ply(tmp_path / "chunks.ply")
    np.testing.assert_array_equal(read_points, points)
    np.testing.assert_array_equal(read_colors, colors)
    with pytest.raises(ValueError, match="2 points written, 6 announced"):
        with PlyWriter(tmp_path / "short.ply", 6) as ply:
            ply.add(points[:2], colors[:2])
    assert not (tmp_path / "short.ply").exists()
