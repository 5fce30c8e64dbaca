"""Procedural weights: bit for bit against the stored golden weights, and the DPT manifest sums."""

import json

import torch
from safetensors.torch import load_file

from geoadapt.backbones.dust3r.procedural import procedural_state_dict, procedural_tensor

from .golden import load_meta_and_weights


def _manifest(reference_dir, case):
    meta = json.loads((reference_dir / "dust3r" / f"{case}.meta.json").read_text())
    return meta, meta["state_dict_manifest"]


def test_generator_is_bit_identical_to_the_stored_weights(reference_dir):
    meta, manifest = _manifest(reference_dir, "golden_linear_tiny")
    stored = load_file(str(reference_dir / "dust3r" / "golden_linear_tiny.weights.safetensors"))
    generated = procedural_state_dict({e["key"]: e["shape"] for e in manifest}, meta["weights"]["salt"])
    assert list(generated) == [e["key"] for e in manifest] and set(stored) == set(generated)
    for key, value in stored.items():
        assert torch.equal(generated[key], value), key


def test_generator_reproduces_the_dpt_manifest(reference_dir):
    meta, generated = load_meta_and_weights(reference_dir / "dust3r", "golden_dpt_tiny")
    manifest = meta["state_dict_manifest"]
    assert len([e for e in manifest if e["alias_of"]]) == 8 and list(generated) == [e["key"] for e in manifest]
    for entry in manifest:
        value = generated[entry["key"]]
        assert value.flatten()[:3].tolist() == entry["first3"], entry["key"]
        assert abs(value.double().sum().item() - entry["sum"]) <= 1e-9 * max(1.0, entry["abs_sum"]), entry["key"]
        assert abs(value.double().abs().sum().item() - entry["abs_sum"]) <= 1e-9 * max(1.0, entry["abs_sum"])


def test_value_rules():
    bias = procedural_tensor("x.bias", (1000,), "s")
    scale = procedural_tensor("x.weight", (1000,), "s")
    conv = procedural_tensor("c.weight", (4, 3, 2, 2), "s")
    assert bias.abs().max() < 0.1 and (scale - 1).abs().max() < 0.2 and scale.min() > 0.8
    assert conv.abs().max() <= 0.85 * (3 / 12) ** 0.5
    assert not torch.equal(procedural_tensor("x.bias", (1000,), "t"), bias)
