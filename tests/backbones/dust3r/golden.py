"""Helpers shared by the DUSt3R tests: reading a golden case of ``tests/reference/dust3r``."""

import functools
import json

import torch
from safetensors.torch import load_file

from geoadapt.backbones.dust3r import Dust3rBackbone, Dust3rConfig, parse_constructor_string, procedural_state_dict

OUTPUT_KEYS = {"view1.pts3d": (0, "pts3d"), "view1.conf": (0, "conf"), "view2.conf": (1, "conf"),
               "view2.pts3d_in_other_view": (1, "pts3d_in_other_view")}


@functools.lru_cache(maxsize=None)
def load_meta_and_weights(folder, case):
    """The case's meta.json and its procedural weights (generated once per test run)."""
    meta = json.loads((folder / f"{case}.meta.json").read_text())
    manifest = meta["state_dict_manifest"]
    weights = procedural_state_dict({e["key"]: e["shape"] for e in manifest}, meta["weights"]["salt"],
                                    {e["key"]: e["alias_of"] for e in manifest if e["alias_of"]})
    return meta, weights


def load_case(reference_dir, case):
    folder = reference_dir / "dust3r"
    meta, weights = load_meta_and_weights(folder, case)
    config = Dust3rConfig.from_kwargs(parse_constructor_string(meta["model_string"]))
    model = Dust3rBackbone(config).eval()
    model.load_state_dict(weights, strict=True)
    inputs = load_file(str(folder / f"{case}.inputs.safetensors"))
    outputs = load_file(str(folder / f"{case}.outputs.safetensors"))
    return meta, model, weights, inputs, outputs


def unit_images(inputs):
    """The stored uint8 sources as ``[B, 2, 3, H, W]`` in [0, 1]."""
    views = [inputs[f"view{v}.img_uint8_hwc"].permute(0, 3, 1, 2).float() / 255 for v in (1, 2)]
    return torch.stack(views, dim=1)


def assert_close(actual, expected, tol, name):
    excess = ((actual - expected).abs() - (tol + tol * expected.abs())).max().item()
    assert excess <= 0, f"{name}: |actual - expected| exceeds atol=rtol={tol} by up to {excess:.3g}"
