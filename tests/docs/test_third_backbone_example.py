"""docs/examples/third_backbone.py: a new family registers, takes LoRA + DRM, and trains with conf_regr3d."""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

import geoadapt
from geoadapt.registry import LOSSES

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "third_backbone.py"


@pytest.fixture(scope="module")
def example():
    name = "geoadapt_docs_third_backbone"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, EXAMPLE)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules[name] = module
    return sys.modules[name]


def test_example_is_short():
    assert len(EXAMPLE.read_text().splitlines()) < 100


def test_registered_backbone_adapts_and_trains(example):
    torch.set_num_threads(1)
    model = geoadapt.create_backbone("joint_pair_vit_small", dim=48, depth=2, heads=2)
    assert isinstance(model, example.JointPairViT) and model.preset == "joint_pair_vit_small"
    images = torch.rand(2, 2, 3, 64, 64)
    base = model(images).points.detach()
    for p in model.parameters():
        p.requires_grad_(False)
    geoadapt.attach_lora(model, rank=2, targets=r"blocks\.\d+\.attn\.(qkv|proj)")
    geoadapt.attach_drm(model, layers=2, encoder="test_resnet")
    before = model(images).points.detach()
    torch.testing.assert_close(before, base)  # identity at attachment (LoRA B = 0, zero-initialised fusion)
    trainable = [p for n, p in model.named_parameters() if "lora_" in n or n.startswith("drm.")]
    for p in trainable:
        p.requires_grad_(True)

    depth = torch.rand(2, 2, 64, 64) + 1
    K = torch.tensor([[60.0, 0, 32], [0, 60.0, 32], [0, 0, 1]]).expand(2, 2, 3, 3)
    batch = {"images": images, "depth": depth, "K": K, "world_from_cam": torch.eye(4).expand(2, 2, 4, 4)}
    objective = LOSSES.get("conf_regr3d")()
    optimizer = torch.optim.Adam(trainable, lr=1e-3)
    loss, _ = objective(batch, model)
    loss.backward()
    assert all(p.grad is not None for n, p in model.named_parameters() if "lora_B" in n)
    optimizer.step()
    assert not torch.equal(model(images).points, before)
