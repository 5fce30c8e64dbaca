"""``geoadapt demo``: the before / after table, the cached render, and the whole pipeline on tiny settings."""

import json

import pytest

from geoadapt.cli.main import main
from geoadapt.demo import DemoSettings, _demo_recipe, comparison_rows, format_comparison, render_demo_data, run_demo


def _results(abs_rel, ate):
    return {"protocols": {"depth": {"metrics": {"abs_rel": abs_rel, "a1": 0.5}},
                          "pose": {"metrics": {}, "clips": {"metrics": {"chain": {"ate": ate}}}}}}


def test_comparison_rows_say_which_way_each_metric_moved():
    rows = {name: (old, new, verdict) for name, old, new, verdict in comparison_rows(_results(0.3, 2.0),
                                                                                     _results(0.1, 3.0))}
    assert rows["depth abs_rel"] == (0.3, 0.1, "better")
    assert rows["pose clip_chain/ate"] == (2.0, 3.0, "worse")
    assert rows["depth a1"] == (0.5, 0.5, "")  # unchanged: no verdict
    table = format_comparison(comparison_rows(_results(0.3, 2.0), _results(0.1, 3.0)))
    assert "| depth abs_rel | 0.3000 | 0.1000 | better |" in table


def test_settings_refuse_overlapping_or_unknown_sequences(tmp_path):
    with pytest.raises(ValueError, match="overlap"):
        DemoSettings(out=tmp_path, train=("S1", "S4"), test=("S4",))
    with pytest.raises(ValueError, match="S9"):
        DemoSettings(out=tmp_path, train=("S9",))


@pytest.mark.parametrize("pose_alignment", [True, False])
def test_the_demo_adds_pose_alignment_unless_told_not_to(tmp_path, pose_alignment):
    settings = DemoSettings(out=tmp_path, pose_alignment=pose_alignment, overrides=("train.lr=1e-3",))
    recipe = _demo_recipe(settings, tmp_path, "cpu")
    options = recipe.objective.options
    assert (options.get("pose_alignment_steps") == [30, 15]) is pose_alignment
    assert (options.get("pose_alignment_focal") is True) is pose_alignment
    assert (options.get("pose_alignment_start") == "point_maps") is pose_alignment
    assert recipe.train.lr == 1e-3 and recipe.data.split == ["S1", "S2", "S3"]


def test_render_is_cached_and_redone_when_settings_change(tmp_path):
    root = render_demo_data(tmp_path, {"S1": 1, "S2": 2}, frames=3, size=32, progress=False)
    manifest = root / "demo_data.json"
    assert json.loads(manifest.read_text())["sequences"] == {"S1": 1, "S2": 2}
    image = next((root / "SyntheticColon_S1" / "Frames_S1").glob("FrameBuffer_*.png"))
    stamp = image.stat().st_mtime_ns
    render_demo_data(tmp_path, {"S1": 1, "S2": 2}, frames=3, size=32, progress=False)
    assert image.stat().st_mtime_ns == stamp  # reused, not rendered again
    render_demo_data(tmp_path, {"S1": 1, "S2": 2}, frames=4, size=32, progress=False)
    assert json.loads(manifest.read_text())["frames"] == 4


def test_processes_sharing_the_cache_render_it_once(tmp_path, monkeypatch):
    # Without the lock both callers find no manifest and write the same files while the other may read them.
    import threading
    import time

    import geoadapt.data.synthetic as synthetic

    rendered, original = [], synthetic.render_colon_sequence

    def slow_render(*args, **kwargs):
        rendered.append(args[0])
        time.sleep(0.2)
        return original(*args, **kwargs)

    monkeypatch.setattr(synthetic, "render_colon_sequence", slow_render)
    root = tmp_path / "cache"
    callers = [threading.Thread(target=render_demo_data, args=(root, {"S1": 1, "S2": 2}, 3, 32),
                                kwargs={"progress": False}) for _ in range(2)]
    for caller in callers:
        caller.start()
    for caller in callers:
        caller.join()
    assert sorted(rendered) == [1, 2]
    assert json.loads((root / "demo_data.json").read_text())["sequences"] == {"S1": 1, "S2": 2}


TINY = ("adapters.lora.rank=2", "adapters.drm.encoder=test_resnet", "adapters.drm.layers=1", "objective.scales=1",
        "train.warmup_stage.steps=1")


@pytest.mark.slow
def test_demo_runs_end_to_end_and_writes_the_report(tmp_path):
    settings = DemoSettings(out=tmp_path / "out", cache=tmp_path / "cache", frames=5, size=128, steps=2,
                            sequences={"S1": 1, "S4": 4}, train=("S1",), test=("S4",), clip_frames=3,
                            depth_frames=1, overrides=TINY, progress=False)
    result = run_demo(settings, echo=lambda _: None)
    out = tmp_path / "out"
    report = (out / "report.md").read_text()
    assert "| depth abs_rel |" in report and "zero-shot" in report
    for name in ("trajectory.png", "loss.png", "results_before.json", "results_after.json",
                 "run/adapters.safetensors"):
        assert (out / name).is_file(), name
    assert len(list(out.glob("depth_S4_*.png"))) == 1
    rows = {name: (old, new) for name, old, new, _ in result["rows"]}
    old, new = rows["depth abs_rel"]
    assert 0 < old < 10 and 0 < new < 10
    with pytest.raises(FileExistsError, match="earlier demo run"):
        run_demo(settings, echo=lambda _: None)


def test_demo_smoke_one_step_at_64_px(tmp_path):
    """The whole pipeline in the default suite: 64 px (4 x 4 tokens), 4 frames, one adaptation step."""
    settings = DemoSettings(out=tmp_path / "out", cache=tmp_path / "cache", frames=4, size=64, steps=1,
                            sequences={"S1": 1, "S4": 4}, train=("S1",), test=("S4",), clip_frames=3,
                            depth_frames=1, overrides=TINY[:-1] + ("train.warmup_stage.steps=0",), progress=False)
    result = run_demo(settings, echo=lambda _: None)
    assert (tmp_path / "out" / "report.md").is_file() and (tmp_path / "out" / "trajectory.png").is_file()
    assert {name for name, *_ in result["rows"]} >= {"depth abs_rel", "pose clip_chain/ate"}


def test_demo_command_is_listed(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "--steps" in capsys.readouterr().out
