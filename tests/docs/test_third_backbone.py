"""docs/examples/third_backbone.py (docs/extending.md): a third backbone family works with the registry, both
adapters, adapter files and the ColonAdapter objective, unchanged."""

import re
from pathlib import Path

import pytest
import torch
from module_files import load_module_once

import geoadapt
from geoadapt.checks import ShapeError
from geoadapt.plugins.lora import lora_targets
from geoadapt.plugins.objectives import ColonAdapterObjective

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "third_backbone.py"
MODULE_NAME = "geoadapt_docs_example_third_backbone"
TARGETS = ["attn.qkv", "attn.proj"]


@pytest.fixture(scope="module")
def example():
    """The example, executed once per process (executing it again would register its names twice)."""
    return load_module_once(MODULE_NAME, EXAMPLE)


@pytest.fixture
def images():
    return torch.rand(2, 2, 3, 32, 48)


def _code_lines(path: Path) -> int:
    return sum(1 for line in path.read_text().splitlines() if line.strip() and not line.strip().startswith("#"))


def test_the_example_is_under_100_lines_of_code():
    assert _code_lines(EXAMPLE) < 100


def test_create_backbone_builds_the_registered_family(example, images):
    assert "tiny_pair_vit" in geoadapt.list_backbones()
    model = geoadapt.create_backbone("tiny_pair_vit", dim=32, depth=2, num_heads=2)
    assert isinstance(model, example.TinyPairViT) and model.preset == "tiny_pair_vit" and not model.training
    assert model.config == {"dim": 32, "depth": 2, "num_heads": 2, "patch_size": 8}
    output = model(images)
    assert output.points.shape == (2, 2, 32, 48, 3) and output.conf.shape == (2, 2, 32, 48)
    assert bool((output.conf >= 1).all()) and bool((output.points[..., 2] > 0).all())
    assert [site.block for site in model.injection_sites()] == [None, 0, 1]
    with pytest.raises(ShapeError, match="exactly 2 views"):
        model(torch.rand(1, 3, 3, 32, 48))
    with pytest.raises(ValueError, match="multiple"):
        model(torch.rand(1, 2, 3, 30, 48))


def test_pretrained_weights_load_through_the_factory(example, images, tmp_path):
    from safetensors.torch import save_file

    trained = geoadapt.create_backbone("tiny_pair_vit")
    save_file(trained.state_dict(), str(tmp_path / "tiny.safetensors"))
    loaded = geoadapt.create_backbone("tiny_pair_vit", pretrained=str(tmp_path / "tiny.safetensors"))
    torch.testing.assert_close(loaded(images).points, trained(images).points, rtol=0, atol=0)


def test_drm_and_lora_attach_unchanged_and_gradients_reach_only_the_adapters(example, images):
    model = geoadapt.create_backbone("tiny_pair_vit")
    before = model(images)
    geoadapt.attach_drm(model, layers=2)
    geoadapt.attach_lora(model, targets=TARGETS)
    assert model.drm.schedule == {"patch_embed": 0, "blocks.0": 1, "blocks.1": 2}
    assert lora_targets(model) == tuple(f"blocks.{i}.{t}" for i in range(3) for t in TARGETS)
    after = model(images)
    torch.testing.assert_close(after.points, before.points, rtol=0, atol=0)
    torch.testing.assert_close(after.conf, before.conf, rtol=0, atol=0)

    (after.points.square().mean() + after.conf.mean()).backward()
    trainable = {name: p for name, p in model.named_parameters() if p.requires_grad}
    assert trainable and all(name.startswith("drm.") or "lora_" in name for name in trainable)
    for kind in ("drm.fusions", "lora_B"):  # the zero-initialised outputs of each adapter get a gradient
        grads = [p.grad for name, p in trainable.items() if kind in name]
        assert grads and all(g is not None and bool(g.abs().sum() > 0) for g in grads), kind
    assert all(p.grad is None for p in model.parameters() if not p.requires_grad)


def test_the_registered_lora_preset_and_layers(example):
    model = geoadapt.attach_lora(geoadapt.create_backbone("tiny_pair_vit"), layers=2)
    assert lora_targets(model) == ("blocks.0.attn.qkv", "blocks.0.attn.proj", "blocks.1.attn.qkv", "blocks.1.attn.proj")


def test_adapter_files_round_trip(example, images, tmp_path):
    model = geoadapt.create_backbone("tiny_pair_vit")
    base_weights = {key: value.clone() for key, value in model.state_dict().items()}
    geoadapt.attach_lora(model, targets=TARGETS)
    geoadapt.attach_drm(model, layers=1, encoder="test_resnet")
    with torch.no_grad():  # move the adapters off their zero start, so the round trip has something to restore
        for name, parameter in model.named_parameters():
            if parameter.requires_grad:
                parameter.add_(0.01 * torch.randn_like(parameter))
    geoadapt.save_adapters(model, tmp_path / "adapters.safetensors")
    fresh = geoadapt.create_backbone("tiny_pair_vit")
    fresh.load_state_dict(base_weights)
    assert fresh(images).points.ne(model(images).points).any()
    geoadapt.load_adapters(fresh, tmp_path / "adapters.safetensors")
    torch.testing.assert_close(fresh(images).points, model(images).points, rtol=0, atol=0)


def test_the_colonadapter_objective_trains_its_adapters(example):
    model = geoadapt.create_backbone("tiny_pair_vit")
    geoadapt.attach_lora(model, targets=TARGETS)
    geoadapt.attach_drm(model, layers=2, encoder="test_resnet")
    tiny = {f"{net}_options": {"encoder": {"encoder": "test_resnet"}} for net in ("flow_net", "appearance_net",
                                                                                   "pose_net")}
    objective = ColonAdapterObjective(**tiny)
    batch = {"images": torch.rand(1, 3, 3, 64, 64), "offsets": torch.tensor([[-1, 0, 1]])}
    loss, terms = objective(batch, model, "main")
    assert torch.isfinite(loss) and all(torch.isfinite(value) for value in terms.values())
    loss.backward()
    groups = objective.parameter_groups(model)["main"]
    adapters = [p for p in model.parameters() if p.requires_grad]
    assert all(any(p is q for q in groups) for p in adapters)
    assert any(p.grad is not None and bool(p.grad.abs().sum() > 0) for name, p in model.named_parameters()
               if re.match(r"drm\.fusions\.", name))
