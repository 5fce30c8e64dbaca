"""Frame folders and videos without ground truth; EndoMapper calibration XML."""

import cv2
import numpy as np
import pytest

from geoadapt.data import DataFormatError
from geoadapt.data.video import read_endomapper_calibration, read_frames
from geoadapt.registry import DATASETS

XML = """<?xml version="1.0"?>
<rig>
  <camera>
    <camera_model name="" index="0" serialno="-1" type="calibu_fu_fv_u0_v0_kb4" version="9">
      <width>32</width>
      <height>24</height>
      <params> [ 20.5; 20.7; 16.2; 11.9; -0.1; 0.01; -0.002; 0.0003 ] </params>
    </camera_model>
  </camera>
</rig>
"""


def _write_frames(folder, names, height=24, width=32):
    folder.mkdir(parents=True)
    for value, name in enumerate(names):
        cv2.imwrite(str(folder / name), np.full((height, width, 3), 20 * value, np.uint8))


def test_frame_folder_is_ordered_by_the_number_in_the_name(tmp_path):
    _write_frames(tmp_path / "seq", ["out10.png", "out2.png", "out7.png"])
    (sequence,) = read_frames(tmp_path / "seq")
    assert sequence.frame_indices.tolist() == [2, 7, 10]
    image, depth = sequence.load(0)
    assert depth is None and np.allclose(image, 20 / 255)  # out2.png was written second
    dataset = DATASETS.get("frames").open(tmp_path / "seq", offsets=(0, 1))
    sample = dataset[1]
    assert "depth" not in sample and "world_from_cam" not in sample
    assert sample["frame_index"].tolist() == [7, 10]
    assert sample["K"].shape == (2, 3, 3) and sample["K"][0, 0, 2] == 16.0


def test_folder_of_sequences_and_a_video(tmp_path):
    _write_frames(tmp_path / "a", ["f1.jpg", "f2.jpg"])
    _write_frames(tmp_path / "b", ["f1.png", "f2.png", "f3.png"])
    writer = cv2.VideoWriter(str(tmp_path / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24))
    for value in range(4):
        writer.write(np.full((24, 32, 3), 60 * value, np.uint8))
    writer.release()
    sequences = {s.name: s for s in read_frames(tmp_path)}
    assert sorted(sequences) == ["a", "b", "clip"]
    assert len(sequences["clip"]) == 4
    image, _ = sequences["clip"].load(2)
    assert abs(float(image.mean()) - 120 / 255) < 0.03  # MJPG is lossy
    assert len(read_frames(tmp_path, ["b"])[0]) == 3


def test_endomapper_calibration_and_undistortion(tmp_path):
    (tmp_path / "Endoscope_01_geometrical.xml").write_text(XML)
    camera = read_endomapper_calibration(tmp_path / "Endoscope_01_geometrical.xml")
    assert (camera.fx, camera.fy, camera.cx, camera.cy, camera.k) == (20.5, 20.7, 16.2, 11.9,
                                                                       (-0.1, 0.01, -0.002, 0.0003))
    _write_frames(tmp_path / "seq", ["1.png", "2.png"])
    (sequence,) = read_frames(tmp_path / "seq", calibration=tmp_path / "Endoscope_01_geometrical.xml")
    np.testing.assert_allclose(sequence.K[0], camera.matrix)
    (undistorted,) = read_frames(tmp_path / "seq", calibration=camera, undistort=True)
    np.testing.assert_allclose(undistorted.K[0, :2, 2], [16.0, 12.0])
    assert undistorted.load(0)[0].shape == (24, 32, 3)


def test_bad_input_is_named(tmp_path):
    _write_frames(tmp_path / "seq", ["1.png", "2.png"])
    cv2.imwrite(str(tmp_path / "seq" / "3.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(DataFormatError, match="3.png: frame is 10x10"):
        read_frames(tmp_path / "seq")
    (tmp_path / "bad.xml").write_text("<rig><params>[1; 2]</params><width>3</width><height>4</height></rig>")
    with pytest.raises(DataFormatError, match="8 numbers"):
        read_endomapper_calibration(tmp_path / "bad.xml")
    with pytest.raises(ValueError, match="needs a calibration"):
        read_frames(tmp_path / "seq", undistort=True)
    (tmp_path / "seq" / "3.png").write_bytes(b"garbage")
    with pytest.raises(DataFormatError, match="3.png: not a PNG"):
        read_frames(tmp_path / "seq")
