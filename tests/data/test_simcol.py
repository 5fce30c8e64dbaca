"""SimCol3D: exact write/read-back through the real layout, the file formats, handedness, K readings and bad input."""

import warnings

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from geoadapt.data import DataFormatError
from geoadapt.data.simcol import (mm_to_simcol_depth, read_simcol, read_simcol_camera, simcol_depth_to_mm,
                                  unity_to_opencv, write_simcol_sequence)
from geoadapt.registry import DATASETS


def _random_poses(count, rng):
    poses = np.tile(np.eye(4), (count, 1, 1))
    poses[:, :3, :3] = Rotation.random(count, random_state=int(rng.integers(1000))).as_matrix()
    poses[:, :3, 3] = rng.normal(0, 50, (count, 3))
    return poses


@pytest.fixture()
def written(tmp_path):
    """Two sequences in two camera folders, written by the SimCol3D writer."""
    rng = np.random.default_rng(0)
    truth = {}
    for folder, name, focal in (("SyntheticColon_I", "S1", 9.5), ("SyntheticColon_II", "B5", 7.0)):
        count, height, width = 4, 10, 12
        images = rng.uniform(0, 1, (count, height, width, 3)).astype(np.float32)
        depth = rng.uniform(1, 199, (count, height, width)).astype(np.float32)
        depth[:, 0, 0] = 0.0  # invalid stays invalid
        K = np.array([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1]])
        poses = _random_poses(count, rng)
        write_simcol_sequence(tmp_path / folder, name, images, depth, poses, K)
        truth[name] = (images, depth, poses, K)
    return tmp_path, truth


def test_write_then_read_back_is_exact(written):
    root, truth = written
    sequences = {s.name: s for s in read_simcol(root)}
    assert sorted(sequences) == ["B5", "S1"]
    for name, (images, depth, poses, K) in truth.items():
        seq = sequences[name]
        np.testing.assert_allclose(seq.world_from_cam, poses, atol=1e-9)
        np.testing.assert_allclose(seq.K[0], K, atol=1e-12)
        for i in range(len(seq)):
            image, depth_read = seq.load(i)
            np.testing.assert_allclose(image, images[i], atol=0.5 / 255 + 1e-6)
            np.testing.assert_allclose(depth_read, depth[i], atol=200 / 65280 / 2 + 1e-5)
            assert depth_read[0, 0] == 0.0


def test_depth_coding_is_the_challenge_conversion():
    np.testing.assert_allclose(simcol_depth_to_mm(np.array([0, 65280, 32640], dtype=np.uint16)), [0, 200, 100])
    assert mm_to_simcol_depth(np.array([250.0]))[0] == 65280  # saturates as the release does


def test_reads_a_handwritten_simcol_folder_with_rgba_and_unity_poses(tmp_path):
    """Files written by hand in the release's exact format: RGBA PNG, cm, left-handed Unity poses."""
    folder = tmp_path / "SyntheticColon_I"
    frames = folder / "Frames_S5"
    frames.mkdir(parents=True)
    (folder / "cam.txt").write_text("227.60416 0 227.60416 0 237.5 237.5 0 0 1\n")
    for i in range(3):
        rgba = np.zeros((6, 8, 4), np.uint8)
        rgba[..., 2] = 255  # BGRA: red channel full
        rgba[..., 3] = 255
        cv2.imwrite(str(frames / f"FrameBuffer_{i:04d}.png"), rgba)
        cv2.imwrite(str(frames / f"Depth_{i:04d}.png"), np.full((6, 8), 32640 + i, np.uint16))
    # Unity: camera 0 at the origin, camera 1 moved 1 cm along Unity +y (up) and turned 90 deg about Unity y.
    (folder / "SavedPosition_S5.txt").write_text("0 0 0\n0 1 0\n0 2 0\n")
    half = np.sin(np.pi / 4)
    (folder / "SavedRotationQuaternion_S5.txt").write_text(f"0 0 0 1\n0 {half} 0 {half}\n0 0 0 1\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dataset = DATASETS.get("simcol3d").open(tmp_path, split="test", offsets=(0, 1))
    sample = dataset[0]
    assert sample["sequence"] == "S5" and sample["frame_index"].tolist() == [0, 1]
    assert torch.allclose(sample["images"][:, 0], torch.ones(2, 6, 8)) and sample["images"][:, 1:].max() == 0
    assert torch.allclose(sample["depth"][0], torch.full((6, 8), 100.0))
    # Unity up (+y) is OpenCV down (-y): the camera moved 10 mm up, i.e. to y = -10 mm.
    assert torch.allclose(sample["world_from_cam"][1, :3, 3], torch.tensor([0.0, -10.0, 0.0]))
    # A left-handed rotation about y becomes the opposite-signed right-handed one.
    expected = np.diag([1.0, -1.0, 1.0]) @ Rotation.from_quat([0, half, 0, half]).as_matrix() @ np.diag([1, -1, 1.0])
    assert torch.allclose(sample["world_from_cam"][1, :3, :3].double(), torch.from_numpy(expected), atol=1e-6)
    assert np.isclose(np.linalg.det(sample["world_from_cam"][1, :3, :3].numpy()), 1.0)
    assert torch.allclose(sample["K"][0], torch.tensor([[227.60416, 0, 237.5], [0, 227.60416, 237.5], [0, 0, 1]]))


def test_camera_readings(tmp_path):
    path = tmp_path / "cam.txt"
    path.write_text("227.60416 0 227.60416 0 237.5 237.5 0 0 1\n")
    literal = read_simcol_camera(path, "literal")
    assert literal[0, 0] == pytest.approx(227.60416) and literal[0, 2] == pytest.approx(227.60416)
    assert literal[1, 1] == 237.5 and literal[1, 2] == 237.5
    centred = read_simcol_camera(path)
    assert centred[1, 1] == pytest.approx(227.60416) and centred[0, 2] == 237.5
    path.write_text("200 0 100 0 200 100 0 0 1\n")
    with pytest.raises(DataFormatError, match="intrinsics='literal'"):
        read_simcol_camera(path)


def test_flip_conversion_is_self_inverse_and_keeps_rotations_proper():
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    pose[:3, 3] = [1, 2, 3]
    np.testing.assert_allclose(unity_to_opencv(unity_to_opencv(pose)), pose)
    assert np.isclose(np.linalg.det(unity_to_opencv(pose)[:3, :3]), 1.0)


def test_splits_by_name(written):
    root, _ = written
    assert [s.name for s in read_simcol(root, "train")] == ["S1"]
    with pytest.warns(UserWarning, match="not under the root"):
        assert [s.name for s in read_simcol(root, "test")] == ["B5"]
    assert [s.name for s in read_simcol(root, ["S1"])] == ["S1"]
    assert [s.name for s in read_simcol(root, "B5")] == ["B5"]      # one sequence by its name
    assert [s.name for s in read_simcol(root / "SyntheticColon_II")] == ["B5"]
    with pytest.raises(DataFormatError, match="S9"):
        read_simcol(root, ["S9"])
    with pytest.raises(ValueError, match="unknown SimCol3D split 'val'.*B5, S1"):
        read_simcol(root, "val")


def test_the_paper_s_colon1_splits_keep_to_syntheticcolon_i(tmp_path):
    """train_colon1 / test_colon1: SyntheticColon I only (S*), S5 S10 S15 held out; the B and O parts are left out."""
    rng = np.random.default_rng(0)
    K = np.array([[5.0, 0, 4], [0, 5.0, 4], [0, 0, 1]])
    for folder, name in (("SyntheticColon_I", "S1"), ("SyntheticColon_I", "S5"), ("SyntheticColon_I", "S10"),
                         ("SyntheticColon_II", "B1"), ("SyntheticColon_III", "O1")):
        write_simcol_sequence(tmp_path / folder, name, rng.uniform(0, 1, (2, 8, 8, 3)).astype(np.float32),
                              rng.uniform(1, 199, (2, 8, 8)).astype(np.float32), _random_poses(2, rng), K)
    assert [s.name for s in read_simcol(tmp_path, "train_colon1")] == ["S1"]
    with pytest.warns(UserWarning, match=r"\['S15'\] are not under the root"):
        assert sorted(s.name for s in read_simcol(tmp_path, "test_colon1")) == ["S10", "S5"]
    assert sorted(s.name for s in read_simcol(tmp_path, "train")) == ["B1", "S1"]  # the challenge split: all parts


def test_missing_frame_is_named(written):
    root, _ = written
    (root / "SyntheticColon_I" / "Frames_S1" / "FrameBuffer_0002.png").unlink()
    with pytest.raises(DataFormatError, match="FrameBuffer_0002.png"):
        read_simcol(root)


def test_missing_depth_is_named(written):
    root, _ = written
    (root / "SyntheticColon_I" / "Frames_S1" / "Depth_0001.png").unlink()
    with pytest.raises(DataFormatError, match="Depth_0001.png: file not found"):
        read_simcol(root)


def test_wrong_bit_depth_is_named(written):
    root, _ = written
    path = root / "SyntheticColon_I" / "Frames_S1" / "Depth_0003.png"
    cv2.imwrite(str(path), np.zeros((10, 12), np.uint8))
    with pytest.raises(DataFormatError, match="Depth_0003.png: SimCol3D depth must be 16-bit"):
        read_simcol(root)


def test_missing_pose_line_names_the_file(written):
    root, _ = written
    path = root / "SyntheticColon_I" / "SavedPosition_S1.txt"
    path.write_text("\n".join(path.read_text().splitlines()[:3]) + "\n")
    with pytest.raises(DataFormatError, match="SavedPosition_S1.txt"):
        read_simcol(root)


def test_bad_pose_line_names_file_and_line(written):
    root, _ = written
    path = root / "SyntheticColon_II" / "SavedRotationQuaternion_B5.txt"
    lines = path.read_text().splitlines()
    lines[2] = "0 0 nan 1"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match="SavedRotationQuaternion_B5.txt, line 3"):
        read_simcol(root)


def test_unreadable_frame_is_named(written):
    root, _ = written
    (root / "SyntheticColon_I" / "Frames_S1" / "FrameBuffer_0001.png").write_bytes(b"not a png")
    with pytest.raises(DataFormatError, match="FrameBuffer_0001.png: not a PNG"):
        read_simcol(root)


def test_truncated_depth_is_caught_at_open_with_full_validation(written):
    root, _ = written
    path = root / "SyntheticColon_I" / "Frames_S1" / "Depth_0002.png"
    path.write_bytes(path.read_bytes()[:40])  # the header survives, the pixels do not
    assert len(read_simcol(root)) == 2  # headers alone cannot see it ...
    with pytest.raises(DataFormatError, match="Depth_0002.png: unreadable SimCol3D depth"):
        read_simcol(root, validate="full")  # ... decoding every file does
