"""Golden case golden_vggt_tiny: the official checkpoint layout loads strictly and every output matches."""

import json
import shutil

import pytest
import torch
from safetensors.torch import load_file

import geoadapt
from geoadapt.backbones.vggt.loading import load_vggt_weights
from geoadapt.weights import CheckpointError


@pytest.fixture(scope="module")
def golden(reference_dir):
    folder = reference_dir / "vggt"
    meta = json.loads((folder / "golden_vggt_tiny.meta.json").read_text())
    return {
        "folder": folder,
        "meta": meta,
        "weights": load_file(str(folder / "golden_vggt_tiny.weights.safetensors")),
        "inputs": load_file(str(folder / "golden_vggt_tiny.inputs.safetensors")),
        "outputs": load_file(str(folder / "golden_vggt_tiny.outputs.safetensors")),
    }


def _flatten(predictions, intermediates):
    flat = {}
    for key, value in predictions.items():
        if isinstance(value, list):
            flat.update({f"{key}.{i}": item for i, item in enumerate(value)})
        else:
            flat[key] = value
    flat.update({f"intermediate.{key}": value for key, value in intermediates.items()})
    return flat


def _run_official(model, inputs):
    intermediates = {}
    with torch.no_grad():
        predictions = model.forward_official(inputs["images"], query_points=inputs["query_points"],
                                             intermediates=intermediates)
    return _flatten(predictions, intermediates)


def _assert_all_outputs_match(flat, golden):
    tolerances = golden["meta"]["recommended_tolerance"]["float32_vs_outputs.safetensors"]
    assert set(golden["outputs"]) <= set(flat), f"missing outputs: {set(golden['outputs']) - set(flat)}"
    for key, expected in golden["outputs"].items():
        torch.testing.assert_close(flat[key], expected, msg=lambda m, key=key: f"{key}: {m}", **tolerances[key])


def test_golden_tiny_reproduces_every_output_and_intermediate(golden):
    model = geoadapt.create_backbone("vggt", **golden["meta"]["config"])
    load_vggt_weights(model, golden["weights"], "golden weights")
    flat = _run_official(model, golden["inputs"])
    _assert_all_outputs_match(flat, golden)
    assert len([k for k in flat if k.startswith("intermediate.aggregated_tokens.")]) == 4  # layer 1 not kept
    assert torch.equal(flat["track"][:, 0], golden["inputs"]["query_points"])


def test_float64_model_matches_the_official_float64_run(golden):
    """A much tighter check of the semantics (1e-5 instead of float32 noise): same weights, float64 model."""
    model = geoadapt.create_backbone("vggt", **golden["meta"]["config"])
    load_vggt_weights(model, golden["weights"], "golden weights")
    model = model.double()
    inputs = {key: value.double() for key, value in golden["inputs"].items()}
    flat = _run_official(model, inputs)
    expected = load_file(str(golden["folder"] / "golden_vggt_tiny.outputs_fp64.safetensors"))
    tolerances = golden["meta"]["recommended_tolerance"]["float64_vs_outputs_fp64.safetensors"]
    for key, value in expected.items():
        assert flat[key].dtype == torch.float64, key
        torch.testing.assert_close(flat[key], value, msg=lambda m, key=key: f"{key}: {m}", **tolerances[key])


def test_golden_state_dict_has_the_same_keys_in_the_same_order(golden):
    model = geoadapt.create_backbone("vggt_tiny")
    recorded = [entry["key"] for entry in golden["meta"]["weights"]["keys"]]
    assert list(model.state_dict()) == recorded
    assert sum(p.numel() for p in model.parameters()) == golden["meta"]["weights"]["num_params"]


def test_hugging_face_folder_with_config_json_loads_and_matches(golden, tmp_path):
    config = {k: v for k, v in golden["meta"]["config"].items() if k not in ("seed", "input")}
    (tmp_path / "config.json").write_text(json.dumps(config))
    shutil.copy(golden["folder"] / "golden_vggt_tiny.weights.safetensors", tmp_path / "model.safetensors")
    model = geoadapt.create_backbone("vggt", pretrained=str(tmp_path))
    assert model.config["embed_dim"] == 64 and not model.training
    # built on the meta device, then given the checkpoint's tensors: nothing may be left on meta
    assert not any(t.is_meta for t in [*model.parameters(), *model.buffers()])
    assert not model.aggregator.patch_embed.mask_token.requires_grad
    _assert_all_outputs_match(_run_official(model, golden["inputs"]), golden)


def test_plain_model_pt_state_dict_loads_into_the_tiny_preset(golden, tmp_path):
    torch.save(golden["weights"], tmp_path / "model.pt")
    model = geoadapt.create_backbone("vggt_tiny", pretrained=str(tmp_path / "model.pt"))
    output = model(golden["inputs"]["images"])
    torch.testing.assert_close(output.points, golden["outputs"]["world_points"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(output.depth, golden["outputs"]["depth"][..., 0], rtol=1e-4, atol=1e-4)


def test_wrong_checkpoint_lists_missing_and_unexpected_keys(golden, tmp_path):
    weights = dict(golden["weights"])
    weights.pop("camera_head.embed_pose.weight")
    weights["aggregator.extra.weight"] = torch.zeros(1)
    torch.save(weights, tmp_path / "model.pt")
    with pytest.raises(CheckpointError, match=r"missing: camera_head\.embed_pose\.weight") as error:
        geoadapt.create_backbone("vggt_tiny", pretrained=str(tmp_path / "model.pt"))
    assert "unexpected: aggregator.extra.weight" in str(error.value)


def test_wrong_architecture_reports_shape_mismatch(golden, tmp_path):
    torch.save(golden["weights"], tmp_path / "model.pt")
    with pytest.raises(CheckpointError, match="shape mismatch"):
        geoadapt.create_backbone("vggt_tiny", pretrained=str(tmp_path / "model.pt"),
                                 depth_head={"features": 32})
