"""The vggt_1b preset has exactly the official VGGT-1B state dict (built on the meta device: no 5 GB of RAM)."""

import json

import pytest
import torch

import geoadapt


@pytest.fixture(scope="module")
def model():
    with torch.device("meta"):
        return geoadapt.create_backbone("vggt_1b")


def test_vggt_1b_state_dict_keys_shapes_and_order_match_the_official_list(reference_dir, model):
    recorded = json.loads((reference_dir / "vggt" / "keys_vggt_1b.json").read_text())
    ours = [(key, list(value.shape)) for key, value in model.state_dict().items()]
    assert ours == [(entry["key"], entry["shape"]) for entry in recorded["state_dict"]]
    assert sum(p.numel() for p in model.parameters()) == recorded["num_params"]
    non_persistent = {f"aggregator.{name}" for name, _ in model.aggregator.named_buffers()} - set(model.state_dict())
    assert non_persistent == set(recorded["non_persistent_buffers_not_in_state_dict"])


def test_vggt_1b_injection_sites_are_the_24_global_blocks(model):
    sites = model.injection_sites()
    assert [s.block for s in sites] == list(range(24)) and {s.dim for s in sites} == {1024}
    assert sites[3].name == "aggregator.global_blocks.3" and sites[3].index == 3
