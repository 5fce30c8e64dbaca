"""``geoadapt infer`` end to end on a tiny backbone: every promised file, the last frame, resuming, video, bad input."""

import json

import cv2
import numpy as np
import pytest

from geoadapt.cli.main import main
from geoadapt.infer.pipeline import frame_pairs
from geoadapt.infer.writers import read_ply, read_tum

INFER = ["infer", "--backbone", "dust3r_tiny", "--size", "64", "--no-progress", "--device", "cpu",
         "--points-per-frame", "256"]


def _infer(*argv):
    with pytest.warns(UserWarning, match="randomly initialised"):
        return main([*INFER, *argv])


def test_infer_writes_every_output_and_predicts_the_last_frame(frame_folder, tmp_path, capsys):
    out = tmp_path / "out"
    assert _infer("--input", str(frame_folder), "--out", str(out)) == 0
    names = [f"frame_{t}" for t in range(6)]
    for name in names:
        depth = np.load(out / "depth" / f"{name}.npy")
        conf = np.load(out / "conf" / f"{name}.npy")
        assert depth.shape == conf.shape == (48, 64)                 # the frame's own resolution
        # 48x64 centre-cropped to the 64x64 input: the side columns were not seen, the centre was.
        assert np.isnan(depth[:, 0]).all() and np.isfinite(depth[:, 20:44]).all()
        assert cv2.imread(str(out / "depth" / f"{name}.png")).shape == (48, 64, 3)
    intrinsics = json.loads((out / "intrinsics.json").read_text())
    assert [frame["name"] for frame in intrinsics["frames"]] == names
    assert intrinsics["frame_size"] == [48, 64] and intrinsics["input_size"] == [64, 64]
    timestamps, poses = read_tum(out / "poses_tum.txt")
    assert len(timestamps) == 6 and np.allclose(poses[0], np.eye(4))
    points, colours = read_ply(out / "cloud.ply")
    # 256 points per frame: a stride-4 grid of the 64x64 input, all of it showing the (cropped) frame.
    assert len(points) == 6 * 16 * 16 and colours.shape == (6 * 256, 3)
    assert cv2.imread(str(out / "trajectory.png")) is not None
    assert "6 frames (6 predicted now), 1536 points" in capsys.readouterr().out


def test_infer_with_an_integer_recipe_size_keeps_the_frames_aspect(frame_folder, toy_scene, tmp_path):
    """data.size 64 is the longer side (as in training): 48x64 frames run at 48x64, every pixel seen."""
    recipe = toy_scene.write_recipe(tmp_path / "recipe.yaml", 64)
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match="randomly initialised"):
        main(["infer", "--recipe", str(recipe), "--input", str(frame_folder), "--out", str(out), "--no-progress",
              "--device", "cpu", "--points-per-frame", "256"])
    assert json.loads((out / "intrinsics.json").read_text())["input_size"] == [48, 64]
    assert np.isfinite(np.load(out / "depth" / "frame_0.npy")).all()


def test_infer_on_rendered_synthetic_colon_frames(colon_folder, tmp_path):
    out = tmp_path / "colon_out"
    _infer("--input", str(colon_folder), "--out", str(out))
    names = [f"colon_{t:04d}" for t in range(6)]
    for name in names:
        assert np.isfinite(np.load(out / "depth" / f"{name}.npy")).all()     # square frames: every pixel seen
        assert (out / "depth" / f"{name}.png").is_file() and (out / "conf" / f"{name}.npy").is_file()
    assert len(read_tum(out / "poses_tum.txt")[0]) == 6
    assert len(read_ply(out / "cloud.ply")[0]) == 6 * 256
    assert (out / "trajectory.png").is_file() and (out / "intrinsics.json").is_file()


def test_infer_resumes(frame_folder, tmp_path, capsys):
    import geoadapt
    from safetensors.torch import save_file

    weights = tmp_path / "tiny.safetensors"
    save_file(geoadapt.create_backbone("dust3r_tiny").state_dict(), str(weights))
    out = tmp_path / "out"
    argv = [*INFER, "--pretrained", str(weights), "--input", str(frame_folder), "--out", str(out)]
    main(argv)
    first = np.load(out / "depth" / "frame_3.npy")
    (out / "records" / "frame_3.npz").unlink()
    capsys.readouterr()
    main(argv)
    assert "(1 predicted now)" in capsys.readouterr().out
    np.testing.assert_allclose(np.load(out / "depth" / "frame_3.npy"), first, rtol=1e-5)
    with pytest.raises(SystemExit, match="holds results of another run"):
        main([*argv, "--framing", "pad"])


def test_infer_on_a_video_with_padding(frame_folder, tmp_path):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for t in range(6):
        writer.write(cv2.imread(str(frame_folder / f"frame_{t}.png")))
    writer.release()
    out = tmp_path / "video_out"
    _infer("--input", str(video), "--out", str(out), "--framing", "pad")
    timestamps, _ = read_tum(out / "poses_tum.txt")
    np.testing.assert_allclose(timestamps, np.arange(6) / 10.0)                 # seconds, from the video's fps
    # Padded: the 64x64 input shows the frame in rows 8..55, i.e. 12 of the 16 grid rows.
    assert len(read_ply(out / "cloud.ply")[0]) == 6 * 12 * 16
    assert np.isfinite(np.load(out / "depth" / "000005.npy")).all()


def test_frame_pairs_give_the_last_frame_its_predecessor():
    pairs = [(t, a, b) for t, a, b in frame_pairs(iter(range(4)), 4)]
    assert pairs == [(0, 0, 1), (1, 1, 2), (2, 2, 3), (3, 3, 2)]


def _bad_input(tmp_path, kind):
    if kind == "missing":
        return tmp_path / "nowhere"
    folder = tmp_path / kind
    folder.mkdir()
    if kind == "unreadable":
        cv2.imwrite(str(folder / "a.png"), np.zeros((8, 8, 3), np.uint8))
        (folder / "b.png").write_bytes(b"not an image at all")
    elif kind == "single":
        cv2.imwrite(str(folder / "a.png"), np.zeros((8, 8, 3), np.uint8))
    elif kind == "mixed":
        cv2.imwrite(str(folder / "a.png"), np.zeros((8, 8, 3), np.uint8))
        cv2.imwrite(str(folder / "b.png"), np.zeros((8, 9, 3), np.uint8))
    elif kind == "video":
        (folder / "clip.mp4").write_bytes(b"\x00" * 1000)
        return folder / "clip.mp4"
    return folder


@pytest.mark.parametrize("kind, message", [
    ("missing", "does not exist"), ("empty", "empty: no frames"), ("unreadable", "b.png: not a PNG file"),
    ("single", "at least 2 are needed"), ("mixed", "b.png: frame is 8x9, expected 8x8"),
    ("video", "clip.mp4: OpenCV cannot open this video"),
])
def test_bad_input_fails_before_any_work(tmp_path, kind, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit, match=message):
        main([*INFER, "--input", str(_bad_input(tmp_path, kind)), "--out", str(out)])
    assert not out.exists()


@pytest.mark.parametrize("content, message", [
    ('{"fx": 50}', "expected a key 'K' or the keys fx, fy, cx, cy"),
    ("1 2 3", "expected 9 numbers"),
    ("50 0 32 0 50 24 1 0 1", "not a pinhole K"),
])
def test_bad_calibration(frame_folder, tmp_path, content, message):
    calib = tmp_path / "calib.txt"
    calib.write_text(content)
    with pytest.raises(SystemExit, match=message):
        main([*INFER, "--input", str(frame_folder), "--calib", str(calib), "--out", str(tmp_path / "out")])


def test_calibration_formats_agree(tmp_path):
    from geoadapt.infer.frames import read_calibration

    K = np.array([[50.0, 0, 32], [0, 51, 24], [0, 0, 1]])
    (tmp_path / "a.json").write_text(json.dumps({"K": K.tolist()}))
    (tmp_path / "b.json").write_text(json.dumps({"fx": 50, "fy": 51, "cx": 32, "cy": 24}))
    (tmp_path / "c.txt").write_text("50 51 32 24")
    for name in ("a.json", "b.json", "c.txt"):
        np.testing.assert_array_equal(read_calibration(tmp_path / name), K)


@pytest.mark.parametrize("backbone, size, method", [("pi3_tiny", "56", "model"), ("mast3r_tiny", "64", "matching")])
def test_infer_on_the_new_families_with_their_own_pose_sources(frame_folder, tmp_path, backbone, size, method):
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match="randomly initialised"):
        status = main(["infer", "--backbone", backbone, "--size", size, "--no-progress", "--device", "cpu",
                       "--points-per-frame", "64", "--pose-method", method, "--input", str(frame_folder),
                       "--out", str(out)])
    assert status == 0
    assert json.loads((out / "run.json").read_text())["pose_method"] == method
    assert len(read_tum(out / "poses_tum.txt")[0]) == 6 and np.isfinite(np.load(out / "depth" / "frame_5.npy")).any()
