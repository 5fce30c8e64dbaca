"""Data written again over older data leaves none of the old files; broken data folders and videos are named."""

import os

import pytest

from geoadapt.cli.main import main
from geoadapt.data import DataFormatError
from geoadapt.data.simcol import read_simcol
from geoadapt.demo import render_demo_data
from geoadapt.infer.frames import open_frames


def _frame_files(folder):
    return sorted(p.name for p in folder.iterdir())


def test_the_demo_cache_rendered_again_with_fewer_frames_keeps_no_stale_frames(tmp_path):
    root = render_demo_data(tmp_path / "cache", {"S1": 1}, frames=5, size=32, progress=False)
    render_demo_data(tmp_path / "cache", {"S1": 1}, frames=4, size=32, progress=False)
    frames = root / "SyntheticColon_S1" / "Frames_S1"
    assert _frame_files(frames) == [f"{kind}_{i:04d}.png" for kind in ("Depth", "FrameBuffer") for i in range(4)]
    (sequence,) = read_simcol(root)
    assert len(sequence) == 4  # poses and frames agree
    assert not [p for p in (root / "SyntheticColon_S1").iterdir() if p.name.startswith(".")]  # no staging left


def test_synth_colon_into_an_existing_folder_replaces_the_frames(tmp_path, capsys):
    out = tmp_path / "colon"
    for frames in ("5", "3"):
        assert main(["data", "synth-colon", str(out), "--frames", frames, "--size", "32"]) == 0
    assert len(list((out / "SyntheticColon_1" / "Frames_S1").glob("FrameBuffer_*.png"))) == 3
    assert len(read_simcol(out)[0]) == 3


def test_a_simcol3d_folder_missing_a_frame_names_the_file(tmp_path):
    root = render_demo_data(tmp_path / "cache", {"S1": 1}, frames=3, size=32, progress=False)
    os.remove(root / "SyntheticColon_S1" / "Frames_S1" / "FrameBuffer_0001.png")
    with pytest.raises(DataFormatError, match="FrameBuffer_0001.png"):
        read_simcol(root)


def test_a_simcol3d_pose_file_cut_short_names_the_file(tmp_path):
    root = render_demo_data(tmp_path / "cache", {"S1": 1}, frames=3, size=32, progress=False)
    poses = root / "SyntheticColon_S1" / "SavedPosition_S1.txt"
    poses.write_text(poses.read_text().splitlines()[0] + "\n")
    with pytest.raises(DataFormatError, match="SavedPosition_S1.txt"):
        read_simcol(root)


def test_a_corrupt_video_is_named(tmp_path):
    path = tmp_path / "clip.mp4"
    path.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 4)
    with pytest.raises(DataFormatError, match=rf"{path}: OpenCV cannot open this video"):
        open_frames(path)
