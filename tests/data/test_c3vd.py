"""C3VD: frame matching by parsed index, depth coding, transposed pose layout, occlusion maps, bad input."""

import cv2
import numpy as np
import pytest

from geoadapt.data import DataFormatError
from geoadapt.data.c3vd import c3vd_depth_to_mm, read_c3vd, read_c3vd_occlusion, read_c3vd_poses
from geoadapt.data.cameras import OmnidirectionalCamera
from geoadapt.registry import DATASETS

HEIGHT, WIDTH = 12, 16
TINY_CAMERA = OmnidirectionalCamera(width=WIDTH, height=HEIGHT, cx=7.6, cy=5.9, poly=(10.0, 0.0, -0.004),
                                    c=1.0, d=0.0, e=0.0)


def _pose(i):
    pose = np.eye(4)
    angle = 0.1 * i
    pose[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    pose[:3, 3] = [i, 2.0 * i, -3.0]
    return pose


@pytest.fixture()
def sequence_folder(tmp_path):
    folder = tmp_path / "cecum_t1_a"
    folder.mkdir()
    lines = []
    for i in range(3):
        color = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
        color[..., 1] = 10 * i  # green
        cv2.imwrite(str(folder / f"{i}_color.png"), color)  # unpadded, as some releases name them
        depth = np.full((HEIGHT, WIDTH), 32768 + i, np.uint16)
        depth[0, 0], depth[0, 1] = 0, 65535
        cv2.imwrite(str(folder / f"{i:04d}_depth.tiff"), depth)
        occlusion = np.zeros((HEIGHT, WIDTH), np.uint8)
        occlusion[1, 1] = 255
        cv2.imwrite(str(folder / f"{i:04d}_occlusion.png"), occlusion)
        lines.append(",".join(repr(float(v)) for v in _pose(i).T.reshape(-1)))  # C3VD flattens column-major
    (folder / "pose.txt").write_text("\n".join(lines) + "\n")
    return folder


def test_reads_values_units_and_pose_layout(sequence_folder):
    (sequence,) = read_c3vd(sequence_folder.parent, camera=TINY_CAMERA)
    assert sequence.name == "cecum_t1_a" and sequence.frame_indices.tolist() == [0, 1, 2]
    np.testing.assert_allclose(sequence.world_from_cam[2], _pose(2))
    image, depth = sequence.load(1)
    assert np.allclose(image[..., 1], 10 / 255) and np.all(image[..., [0, 2]] == 0)
    np.testing.assert_allclose(depth[5, 5], 32769 / 65535 * 100, rtol=1e-6)
    assert depth[0, 0] == 0 and depth[0, 1] == 0  # both invalid codes
    assert read_c3vd_occlusion(sequence.metadata["occlusion"][0])[1, 1]
    np.testing.assert_allclose(sequence.K[0], [[10.0, 0, 7.6], [0, 10.0, 5.9], [0, 0, 1]])


def test_registry_entry_and_snippets(sequence_folder):
    spec = DATASETS.get("c3vd")
    assert spec.units == "mm" and spec.depth_range == (0.0, 100.0)
    dataset = spec.open(sequence_folder, camera=TINY_CAMERA, offsets=(-1, 0, 1))
    assert len(dataset) == 1
    sample = dataset[0]
    assert sample["images"].shape == (3, 3, HEIGHT, WIDTH) and sample["depth"].shape == (3, HEIGHT, WIDTH)


def test_undistort_gives_pinhole_frames_whose_depth_is_consistent(sequence_folder):
    (sequence,) = read_c3vd(sequence_folder, camera=TINY_CAMERA, undistort=True)
    image, depth = sequence.load(0)
    assert image.shape == (HEIGHT, WIDTH, 3) and depth.shape == (HEIGHT, WIDTH)
    np.testing.assert_allclose(sequence.K[0], [[10.0, 0, WIDTH / 2], [0, 10.0, HEIGHT / 2], [0, 0, 1]])
    assert np.isclose(depth[HEIGHT // 2, WIDTH // 2], 32768 / 65535 * 100, rtol=1e-6)


def test_depth_coding():
    np.testing.assert_allclose(c3vd_depth_to_mm(np.array([0, 65535, 6553, 65534], np.uint16)),
                               [0, 0, 6553 / 65535 * 100, 65534 / 65535 * 100], rtol=1e-6)


def test_pose_last_row_check_names_line(tmp_path):
    path = tmp_path / "pose.txt"
    bad = _pose(0).reshape(-1)  # row-major: the transpose puts the translation in the last row
    bad[3] = 5.0
    path.write_text(",".join(map(str, _pose(0).T.reshape(-1))) + "\n" + ",".join(map(str, bad)) + "\n")
    with pytest.raises(DataFormatError, match=r"pose.txt, line 2: .*last row"):
        read_c3vd_poses(path)


def test_missing_depth_frame_is_named(sequence_folder):
    (sequence_folder / "0001_depth.tiff").unlink()
    with pytest.raises(DataFormatError, match="0001_depth"):
        read_c3vd(sequence_folder, camera=TINY_CAMERA)


def test_missing_pose_line_is_named(sequence_folder):
    path = sequence_folder / "pose.txt"
    path.write_text("\n".join(path.read_text().splitlines()[:2]) + "\n")
    with pytest.raises(DataFormatError, match="pose.txt: 2 poses for 3 frames"):
        read_c3vd(sequence_folder, camera=TINY_CAMERA)


def test_float_depth_is_rejected_at_open(sequence_folder):
    cv2.imwrite(str(sequence_folder / "0002_depth.tiff"), np.ones((HEIGHT, WIDTH), np.float32))
    with pytest.raises(DataFormatError, match="0002_depth.tiff: C3VD depth must be 16-bit"):
        read_c3vd(sequence_folder, camera=TINY_CAMERA)


def test_wrong_camera_size_is_an_error(sequence_folder):
    with pytest.raises(DataFormatError, match="calibrated for 1080x1350"):
        read_c3vd(sequence_folder)
