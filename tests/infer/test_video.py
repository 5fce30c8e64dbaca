"""Whole-video reconstruction (``geoadapt infer --align windowed / global``) on small backbones: every output,
resuming, bad input, keyframes, multi-view chunks, and the window size bounding what is held at once."""

import json
import shutil

import cv2
import numpy as np
import pytest
import torch

import geoadapt
import geoadapt.infer.video as video
from geoadapt.backbone_base import GeometryBackbone
from geoadapt.cli.main import main
from geoadapt.infer.frames import open_frames
from geoadapt.infer.video import VideoSettings, reconstruct_video
from geoadapt.predict.windows import WindowSettings
from geoadapt.infer.writers import read_ply, read_tum
from geoadapt.output import GeometryOutput
from geoadapt.recon import frame_windows

INFER = ["infer", "--backbone", "dust3r_mini", "--pretrained", "bundled", "--no-progress", "--device", "cpu",
         "--points-per-frame", "256", "--align-iters", "5"]


@pytest.fixture
def long_folder(toy_scene, tmp_path):
    """Ten 48 x 64 frames of the toy scene."""
    toy_scene.write_frames(tmp_path / "frames", 10)
    return tmp_path / "frames"


@pytest.fixture(scope="module")
def mini():
    """The bundled pretrained pair model (a random one predicts no usable geometry to align)."""
    return geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()


def _infer(*argv):
    return main([*INFER, *argv])


def test_windowed_writes_every_output_for_every_frame(long_folder, tmp_path, capsys):
    out = tmp_path / "out"
    assert _infer("--input", str(long_folder), "--out", str(out),
                  "--align", "windowed", "--window", "4", "--overlap", "2") == 0
    names = [f"frame_{t}" for t in range(10)]
    for name in names:                                   # the last frame included
        depth = np.load(out / "depth" / f"{name}.npy")
        assert depth.shape == (48, 64) and np.isfinite(depth[:, 20:44]).all() and (depth[:, 20:44] > 0).all()
        assert (out / "depth" / f"{name}.png").is_file() and (out / "conf" / f"{name}.npy").is_file()
    timestamps, poses = read_tum(out / "poses_tum.txt")
    np.testing.assert_array_equal(timestamps, np.arange(10))
    assert np.allclose(poses[0], np.eye(4), atol=1e-5)
    assert [f["name"] for f in json.loads((out / "intrinsics.json").read_text())["frames"]] == names
    chain = json.loads((out / "chain.json").read_text())
    windows = frame_windows(10, 4, 2)                   # (0,4) (2,6) (4,8) (6,10)
    assert [(link["start"], link["stop"]) for link in chain["links"]] == windows
    assert [link["shared"] for link in chain["links"]] == [0, 2, 2, 2]
    assert all(link["residual"] >= 0 for link in chain["links"]) and chain["links"][0]["residual"] == 0
    points, colours = read_ply(out / "cloud.ply")
    assert 0 < len(points) <= 10 * 256 and colours.shape == points.shape and np.isfinite(points).all()
    assert cv2.imread(str(out / "trajectory.png")) is not None
    assert "10 frames in 4 window(s) (4 predicted now)" in capsys.readouterr().out


def test_resume_predicts_only_the_missing_windows(long_folder, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["--input", str(long_folder), "--out", str(out), "--align",
            "windowed", "--window", "4", "--overlap", "2"]
    _infer(*argv)
    first_depth = np.load(out / "depth" / "frame_9.npy")
    first_poses = read_tum(out / "poses_tum.txt")[1]
    (out / "windows" / "000003.npz").unlink()            # as if the run had stopped before the last window
    with pytest.raises(SystemExit, match="pass --resume"):
        _infer(*argv)
    capsys.readouterr()
    _infer(*argv, "--resume")
    assert "(1 predicted now)" in capsys.readouterr().out
    np.testing.assert_allclose(np.load(out / "depth" / "frame_9.npy"), first_depth, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(read_tum(out / "poses_tum.txt")[1], first_poses, atol=1e-4)
    with pytest.raises(SystemExit, match="holds results of another run"):
        _infer(*argv, "--resume", "--window", "5")


def test_global_is_one_window_and_refuses_long_videos(long_folder, mini, tmp_path):
    source = open_frames(long_folder)
    model = mini
    settings = VideoSettings(align="global", pairs=WindowSettings(niter=5))
    summary = reconstruct_video(model, source, tmp_path / "g", image_size=(128, 128), settings=settings,
                                progress=False, points_per_frame=256)
    assert summary["windows"] == 1 and summary["frames"] == 10
    too_few = VideoSettings(align="global", max_global_frames=8, pairs=WindowSettings(niter=5))
    with pytest.raises(ValueError, match="more than 8 .*use --align windowed"):
        reconstruct_video(model, source, tmp_path / "g2", image_size=(128, 128), settings=too_few, progress=False)
    assert not (tmp_path / "g2" / "records").exists() or not any((tmp_path / "g2" / "records").iterdir())


def test_a_video_shorter_than_one_window_is_one_window(long_folder, tmp_path, capsys):
    with pytest.warns(UserWarning, match="10 keyframes, fewer than one window \\(16\\)"):
        _infer("--input", str(long_folder), "--out", str(tmp_path / "out"), "--align", "windowed")
    assert "10 frames in 1 window(s)" in capsys.readouterr().out


def test_an_unreadable_frame_in_the_middle_is_skipped_and_named(long_folder, tmp_path):
    broken = long_folder / "frame_4.png"
    broken.write_bytes(broken.read_bytes()[:60])         # a valid header, a truncated body
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match="frame frame_4 \\(position 4\\) skipped"):
        _infer("--input", str(long_folder), "--out", str(out), "--align", "windowed", "--window", "4",
               "--overlap", "2")
    assert not (out / "depth" / "frame_4.npy").exists() and (out / "depth" / "frame_5.npy").exists()
    timestamps, _ = read_tum(out / "poses_tum.txt")
    np.testing.assert_array_equal(timestamps, [0, 1, 2, 3, 5, 6, 7, 8, 9])


def test_keyframes_skip_frames_without_motion(long_folder, tmp_path):
    for t in (3, 7):                                     # frames 3 and 7 repeat their predecessors exactly
        shutil.copy(long_folder / f"frame_{t - 1}.png", long_folder / f"frame_{t}.png")
    out = tmp_path / "out"
    _infer("--input", str(long_folder), "--out", str(out), "--align", "windowed", "--window", "4", "--overlap",
           "2", "--keyframe-motion", "1e-4")
    timestamps, _ = read_tum(out / "poses_tum.txt")
    np.testing.assert_array_equal(timestamps, [0, 1, 2, 4, 5, 6, 8, 9])
    assert not (out / "depth" / "frame_3.npy").exists()


def test_calibration_is_refused_with_alignment(long_folder, tmp_path):
    calib = tmp_path / "calib.txt"
    calib.write_text("50 50 32 24")
    with pytest.raises(SystemExit, match="--calib is used by --align none only"):
        _infer("--input", str(long_folder), "--calib", str(calib), "--align", "windowed")


def test_a_pair_pose_method_is_refused_with_alignment(long_folder):
    with pytest.raises(SystemExit, match="--pose-method matching is used by --align none only"):
        _infer("--input", str(long_folder), "--pose-method", "matching", "--align", "windowed")


def test_frames_held_at_once_do_not_grow_with_the_video(toy_scene, mini, tmp_path, monkeypatch):
    held = []
    real = video.predict_window

    def recording(model, images, settings):
        held.append(images.shape[0])
        return real(model, images, settings)

    monkeypatch.setattr(video, "predict_window", recording)
    model = mini
    settings = VideoSettings(window=4, overlap=1, pairs=WindowSettings(niter=0, graph="swin-1"))
    peaks = []
    for frames in (6, 12):
        toy_scene.write_frames(tmp_path / f"f{frames}", frames)
        held.clear()
        reconstruct_video(model, open_frames(tmp_path / f"f{frames}"), tmp_path / f"o{frames}", image_size=(128, 128),
                          settings=settings, progress=False, points_per_frame=64)
        peaks.append(max(held))
        assert len(read_tum(tmp_path / f"o{frames}" / "poses_tum.txt")[0]) == frames
    assert peaks == [4, 4]


class _PointsOnly(GeometryBackbone):
    """A multi-view backbone that predicts points and confidence only (no cameras), as a future family might."""

    family = "points_only"
    multi_view = True

    def __init__(self, inner):
        super().__init__()
        self.inner = inner

    def forward(self, images):
        output = self.inner(images)
        return GeometryOutput(points=output.points, conf=output.conf)


@pytest.mark.parametrize("preset, wrap", [("vggt_tiny", False), ("pi3_tiny", False), ("vggt_tiny", True)],
                         ids=["vggt_tiny", "pi3_tiny", "points_only"])
def test_multi_view_backbones_run_on_chunks(colon_folder, tmp_path, monkeypatch, preset, wrap):
    views = []
    real = video.predict_window
    monkeypatch.setattr(video, "predict_window", lambda m, images, s: views.append(images.shape[0]) or
                        real(m, images, s))
    torch.manual_seed(0)
    model = geoadapt.create_backbone(preset).eval()
    model = _PointsOnly(model).eval() if wrap else model
    passes = []
    model.register_forward_pre_hook(lambda module, args: passes.append(args[0].shape[1]))
    settings = VideoSettings(window=4, overlap=2)
    summary = reconstruct_video(model, open_frames(colon_folder), tmp_path / "out", image_size=(56, 56),
                                settings=settings, progress=False, points_per_frame=64)
    assert views == [4, 4] and summary["frames"] == 6     # chunks of 4 frames
    assert passes == [4, 4]                              # one pass each: no pairs
    _, poses = read_tum(tmp_path / "out" / "poses_tum.txt")
    assert len(poses) == 6 and np.isfinite(poses).all()
    assert np.isfinite(np.load(tmp_path / "out" / "depth" / "colon_0005.npy")).all()


@pytest.mark.parametrize("chain_scale", ["shared", "depth"])
def test_exact_pairs_give_an_exact_trajectory_across_windows(oracle_pairs, tmp_path, chain_scale):
    from geoadapt.data.synthetic.colon import render_colon_sequence
    from geoadapt.eval.metrics import ate_sim3

    clip = render_colon_sequence(1, 14, 128, 128)
    folder = tmp_path / "clip"
    folder.mkdir()
    for t, image in enumerate(clip.images):
        cv2.imwrite(str(folder / f"{t:03d}.png"), (image[..., ::-1] * 255).round().astype(np.uint8))
    model = oracle_pairs(clip)
    model.images = torch.stack([torch.from_numpy(cv2.imread(str(folder / f"{t:03d}.png"))[..., ::-1] / 255.0)
                                .permute(2, 0, 1).float() for t in range(14)])   # the frames as decoded
    summary = reconstruct_video(model, open_frames(folder), tmp_path / "out", image_size=(128, 128),
                                settings=VideoSettings(window=6, overlap=2, chain_scale=chain_scale,
                                                       pairs=WindowSettings(niter=30)),
                                progress=False, points_per_frame=256)
    assert summary["windows"] == 3 and summary["unreliable_windows"] == []
    _, poses = read_tum(tmp_path / "out" / "poses_tum.txt")
    path = np.linalg.norm(np.diff(clip.world_from_cam[:, :3, 3], axis=0), axis=1).sum()
    assert ate_sim3(poses, clip.world_from_cam) < 0.01 * path
    chain = json.loads((tmp_path / "out" / "chain.json").read_text())
    assert chain["max_residual"] < 0.01
    assert json.loads((tmp_path / "out" / "run.json").read_text())["video"]["chain_scale"] == chain_scale


def test_an_unknown_chain_scale_is_refused():
    with pytest.raises(ValueError, match="chain_scale"):
        VideoSettings(chain_scale="fitted")
