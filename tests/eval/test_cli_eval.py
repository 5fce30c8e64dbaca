"""``geoadapt eval`` end to end on a tiny backbone, and its bad-input errors."""

import json

import pytest

import geoadapt
from geoadapt.cli.main import main


def test_eval_all_protocols_end_to_end(tmp_path, toy_scene, capsys):
    out = tmp_path / "report"
    with pytest.warns(UserWarning, match="randomly initialised"):
        status = main(["eval", "--backbone", "dust3r_tiny", "--size", "64", "--data", f"toy_plane:{tmp_path}", "--protocol", "all",
                       "--out", str(out), "--no-progress", "--clip-frames", "4", "--device", "cpu"])
    assert status == 0
    results = json.loads((out / "results.json").read_text())
    assert set(results["protocols"]) == {"depth", "pose", "pointmap", "intrinsics"}
    assert results["protocols"]["depth"]["metrics"]["num_images"] == 2 * 7
    assert results["protocols"]["depth"]["settings"]["max_depth"] == 50.0    # the data set's registered cap
    assert set(results["protocols"]["pose"]["per_sequence"]) == {"plane0", "plane1"}
    assert results["protocols"]["pose"]["clips"]["settings"]["seeds"] == {"plane0": 0, "plane1": 1}
    markdown = (out / "results.md").read_text()
    printed = capsys.readouterr().out
    for text in (markdown, printed):
        assert "| depth | abs_rel |" in text and "| pose | ate_sfm5 |" in text and "| intrinsics | focal_abs_rel |" in text
    assert "pose clip seeds" in printed


def test_eval_on_rendered_synthetic_colon(synthetic_colon, tmp_path):
    """The SimCol3D loader end to end: every sequence under the root, the 150 mm SimCol3D cap, all protocols."""
    root, rendered = synthetic_colon
    out = tmp_path / "report"
    with pytest.warns(UserWarning, match="randomly initialised"):
        main(["eval", "--backbone", "dust3r_tiny", "--size", "64", "--data", f"simcol3d:{root}", "--protocol", "all", "--out",
              str(out), "--no-progress", "--clip-frames", "5", "--align-iters", "20", "--device", "cpu"])
    results = json.loads((out / "results.json").read_text())
    depth = results["protocols"]["depth"]
    assert depth["settings"]["max_depth"] == 150.0
    assert set(depth["per_sequence"]) == {"S1", "S2"} and results["settings"]["split"] == "all"
    # Every frame t with a successor is scored once (unless its ground truth lies beyond the cap everywhere).
    assert depth["metrics"]["num_images"] <= 2 * 7
    assert results["protocols"]["pose"]["per_sequence"]["S1"]["num_frames"] == 8
    clips = results["protocols"]["pose"]["clips"]
    # The global aligner runs too; on an untrained model's point maps it may fail, which the report then says.
    assert "chain" in clips["metrics"]
    assert {"trans_dir_deg", "auc30"} <= set(clips["metrics"]["chain"])
    assert 0.0 <= results["protocols"]["pose"]["metrics"]["auc30"] <= 1.0
    assert "global" in clips["metrics"] or any(note.startswith("global: S1") for note in clips["notes"])
    assert all(len(clip) == 5 for clip in clips["settings"]["clips"].values())
    assert (out / "results.md").is_file()


@pytest.mark.parametrize("split, sequences", [("S2", {"S2"}), ("S2,S1", {"S1", "S2"})])
def test_eval_split_is_a_split_name_or_a_list_of_sequences(synthetic_colon, tmp_path, split, sequences):
    root, _ = synthetic_colon
    with pytest.warns(UserWarning, match="randomly initialised"):
        main(["eval", "--backbone", "dust3r_tiny", "--size", "64", "--data", f"simcol3d:{root}", "--split", split,
              "--protocol", "depth", "--out", str(tmp_path), "--no-progress", "--device", "cpu"])
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["protocols"]["depth"]["per_sequence"]) == sequences


@pytest.mark.parametrize("argv, message", [
    (["--data", "toy_plane"], "--data must be NAME:ROOT"),
    (["--data", "no_such_set:/tmp"], "no_such_set"),
    (["--data", "toy_plane:/no/such/folder"], "does not exist"),
])
def test_eval_bad_data_argument(argv, message, toy_scene):
    with pytest.raises(SystemExit, match=message):
        main(["eval", "--backbone", "dust3r_tiny", "--no-progress", *argv])


def test_eval_refuses_an_adapter_file_for_another_backbone(tmp_path, toy_scene):
    import torch
    from safetensors.torch import save_file

    # An adapter file as save_adapters writes it, recorded for another preset (written directly: no peft import).
    record = {"format": 1, "backbone": {"family": "dust3r", "preset": "dust3r_tiny_dpt", "config": {}},
              "adapters": [{"kind": "lora", "config": {"rank": 2}}]}
    adapters = tmp_path / "adapters.safetensors"
    save_file({"dec_blocks.0.attn.qkv.lora_A.default.weight": torch.zeros(2, 64)}, str(adapters),
              metadata={"geoadapt": json.dumps(record)})
    with pytest.raises(SystemExit, match="was trained on backbone preset 'dust3r_tiny_dpt'"):
        main(["eval", "--backbone", "dust3r_tiny", "--adapters", str(adapters), "--data", f"toy_plane:{tmp_path}",
              "--no-progress"])


def test_recipe_gives_backbone_adapters_and_size():
    from geoadapt.eval.loading import load_model

    with pytest.warns(UserWarning):
        loaded = load_model(recipe="colonadapter_tiny", device="cpu")
    assert loaded.image_size == (64, 64) and loaded.model.preset == "dust3r_tiny"
    assert set(geoadapt.model_state(loaded.model).adapters) == {"lora", "drm"}
    assert "untrained recipe adapters" in loaded.description
    with pytest.raises(ValueError, match="exactly one of run .*, recipe .* and backbone"):
        load_model(recipe="colonadapter_tiny", backbone="dust3r_tiny")


def test_eval_brings_frames_to_the_trained_size_of_an_integer_recipe_size(tmp_path, toy_scene, monkeypatch):
    """data.size 64 trained 60x80 frames at 48x64 (the longer side 64, as fit_snippet reads it), not 64x64."""
    import importlib

    evaluate_module = importlib.import_module("geoadapt.eval.evaluate")   # the package's `evaluate` is the function
    open_dataset = evaluate_module.open_eval_dataset
    monkeypatch.setattr(evaluate_module, "open_eval_dataset",
                        lambda name, root, split=None: open_dataset(name, root, split=split, size=(60, 80)))
    recipe = toy_scene.write_recipe(tmp_path / "recipe.yaml", 64)
    out = tmp_path / "report"
    with pytest.warns(UserWarning, match="randomly initialised"):
        main(["eval", "--recipe", str(recipe), "--data", f"toy_plane:{tmp_path}", "--protocol", "depth",
              "--out", str(out), "--no-progress", "--device", "cpu"])
    results = json.loads((out / "results.json").read_text())
    assert results["settings"]["image_size"] == [48, 64]


@pytest.mark.parametrize("backbone, size, pose_options", [
    ("pi3_tiny", "56", ["--pose-method", "model", "--clip-methods", "chain,multiview"]),
    ("mast3r_tiny", "64", ["--pose-method", "matching", "--clip-methods", "chain"]),
])
def test_eval_runs_the_pose_protocol_on_the_new_families(tmp_path, toy_scene, backbone, size, pose_options):
    """π³ with its own poses (pairs, and whole clips in one pass); MASt3R with descriptor matches + PnP-RANSAC."""
    out = tmp_path / "report"
    with pytest.warns(UserWarning, match="randomly initialised"):
        status = main(["eval", "--backbone", backbone, "--size", size, "--data", f"toy_plane:{tmp_path}",
                       "--protocol", "pose", "--out", str(out), "--no-progress", "--clip-frames", "4",
                       "--device", "cpu", *pose_options])
    assert status == 0
    pose = json.loads((out / "results.json").read_text())["protocols"]["pose"]
    assert pose["settings"]["track_length"] == 5 and set(pose["per_sequence"]) == {"plane0", "plane1"}
    assert set(pose["clips"]["metrics"]) == set(pose_options[-1].split(","))
