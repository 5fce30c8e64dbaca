"""A full disk: the error says so and names the file; what was written before is kept; no empty result file."""

import errno
import os

import cv2
import numpy as np
import pytest
import torch

import geoadapt.files
import geoadapt.train.checkpoint as checkpoint_module
from geoadapt.cli.main import main
from geoadapt.eval.report import write_report
from geoadapt.train.checkpoint import atomic_save, load_checkpoint

TORCH_FULL_DISK = "[enforce fail at inline_container.cc:672] . unexpected pos 704 vs 598"  # torch.save's words
NUMPY_FULL_DISK = "4096 requested and 4064 written"  # np.save's words


def _checkpoint_onto_a_full_disk(monkeypatch):
    """``atomic_save``'s temporary file is /dev/full: every write fails with ENOSPC, as on a full disk."""
    def full_temporary(prefix, suffix, dir):
        path = os.path.join(dir, f"{prefix}full{suffix}")
        os.symlink("/dev/full", path)
        return os.open(path, os.O_WRONLY), path

    monkeypatch.setattr(geoadapt.files.tempfile, "mkstemp", full_temporary)


def _torch_writer_reporting_a_full_disk(monkeypatch):
    def save(payload, stream):
        stream.write(b"PK\x03\x04")
        raise RuntimeError(TORCH_FULL_DISK)

    monkeypatch.setattr(checkpoint_module.torch, "save", save)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
@pytest.mark.parametrize("fill", [_checkpoint_onto_a_full_disk, _torch_writer_reporting_a_full_disk],
                         ids=["enospc", "torch-enforce-fail"])
def test_a_checkpoint_save_on_a_full_disk_names_the_file_and_keeps_the_old_one(tmp_path, monkeypatch, fill):
    path = tmp_path / "checkpoint.pt"
    atomic_save({"version": 1, "step": 3, "value": torch.ones(2)}, path)
    fill(monkeypatch)
    with pytest.raises(OSError, match=rf"no space left on device while writing {path}") as raised:
        atomic_save({"version": 1, "step": 6, "value": torch.zeros(2)}, path)
    assert raised.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert load_checkpoint(path)["step"] == 3
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_eval_results_on_a_full_disk_keep_the_earlier_files_and_leave_none_empty(tmp_path, monkeypatch):
    results = {"settings": {"model": "m"}, "protocols": {"depth": {"metrics": {"abs_rel": 0.25}}}}
    write_report(results, tmp_path)
    before = {name: (tmp_path / name).read_text() for name in ("results.json", "results.md")}
    monkeypatch.setattr(geoadapt.files, "open", lambda path, mode: open("/dev/full", mode), raising=False)
    with pytest.raises(OSError, match=rf"no space left on device while writing {tmp_path / 'results.json'}"):
        write_report({**results, "protocols": {"depth": {"metrics": {"abs_rel": 0.5}}}}, tmp_path)
    assert {name: (tmp_path / name).read_text() for name in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json", "results.md"]


def _infer_onto_a_disk_that_fills(argv, monkeypatch, capsys, saves):
    """Run ``geoadapt ARGV`` with ``np.save`` failing as on a full disk after ``saves`` calls; its stderr line."""
    save, calls = np.save, []

    def save_until_the_disk_fills(path, array):
        calls.append(path)
        if len(calls) > saves:
            raise OSError(NUMPY_FULL_DISK)
        save(path, array)

    monkeypatch.setattr(np, "save", save_until_the_disk_fills)
    with pytest.raises(SystemExit):
        main(argv)
    return capsys.readouterr().err.strip()


def test_infer_on_a_full_disk_names_it_and_a_rerun_resumes_from_the_frames_written(tmp_path, monkeypatch, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(0)
    for t in range(6):
        cv2.imwrite(str(frames / f"frame_{t}.png"), rng.integers(0, 255, (32, 32, 3), dtype=np.uint8))
    argv = ["infer", "--backbone", "dust3r_tiny", "--size", "32", "--input", str(frames), "--out",
            str(tmp_path / "out"), "--batch-size", "2", "--no-progress"]
    err = _infer_onto_a_disk_that_fills(argv, monkeypatch, capsys, saves=4)  # two frames (depth and confidence)
    assert err == (f"geoadapt infer: [Errno 28] no space left on device while writing the outputs of frame(s) "
                   f"frame_2..frame_3 in {tmp_path / 'out'}; what was written before is kept")
    assert sorted(p.name for p in (tmp_path / "out" / "records").iterdir()) == ["frame_0.npz", "frame_1.npz"]
    monkeypatch.undo()
    main(argv)
    assert "6 frames (4 predicted now)" in capsys.readouterr().out


def test_windowed_infer_on_a_full_disk_names_the_window_and_a_resume_continues(tmp_path, monkeypatch, capsys):
    from geoadapt.data.synthetic.colon import render_colon_sequence

    frames = tmp_path / "frames"
    frames.mkdir()
    for t, image in enumerate(render_colon_sequence(seed=3, num_frames=8, height=64, width=64).images):
        cv2.imwrite(str(frames / f"frame_{t}.png"), (image[..., ::-1] * 255).round().astype(np.uint8))
    out = tmp_path / "out"
    # The bundled pretrained model: a random one predicts no geometry that windows could be aligned on.
    argv = ["infer", "--backbone", "dust3r_mini", "--pretrained", "bundled", "--input", str(frames), "--out",
            str(out), "--align", "windowed", "--window", "4", "--overlap", "2", "--align-iters", "2",
            "--points-per-frame", "64", "--no-progress"]
    err = _infer_onto_a_disk_that_fills(argv, monkeypatch, capsys, saves=8)  # the first window's four frames
    assert err == (f"geoadapt infer: [Errno 28] no space left on device while writing the outputs of window 1 "
                   f"(frames frame_4..frame_5) in {out}; what was written before is kept")
    assert sorted(p.name for p in (out / "windows").iterdir()) == ["000000.npz"]
    monkeypatch.undo()
    main([*argv, "--resume"])
    assert "8 frames in 3 window(s) (2 predicted now)" in capsys.readouterr().out
