"""π³ against the official code (golden case), and the toolkit conventions of its GeometryOutput."""

import pytest
import torch

import geoadapt
from geoadapt.backbones.pi3 import relative_to_first_view
from geoadapt.checks import ShapeError

from .golden import OUTPUT_KEYS, WEIGHTS, load_case


@pytest.fixture(scope="module")
def model():
    meta, _, _ = load_case()
    return geoadapt.create_backbone("pi3", pretrained=str(WEIGHTS), **meta["config"])


def _tolerance(meta, precision):
    tolerance = meta["recommended_tolerance"][precision]
    return {"rtol": tolerance["rtol"], "atol": tolerance["atol"]}


def test_float32_outputs_and_intermediates_match_the_official_code(model):
    meta, inputs, outputs = load_case()
    intermediates = {}
    with torch.no_grad():
        official = model.forward_official(inputs["images"], intermediates)
    assert list(official) == list(OUTPUT_KEYS)
    for key in OUTPUT_KEYS:
        torch.testing.assert_close(official[key], outputs[key], **_tolerance(meta, "float32"))
    stored = {key[len("intermediate."):]: value for key, value in outputs.items() if key.startswith("intermediate.")}
    stored.pop("decoder_out.pos")  # positions are not a tensor the model keeps
    for key, expected in stored.items():
        actual = intermediates[key].reshape(expected.shape)
        torch.testing.assert_close(actual, expected, rtol=1e-4, atol=1e-4, msg=lambda m, key=key: f"{key}: {m}")


def test_float64_outputs_match_the_official_float64_run():
    """The strict check: the only one that catches a qk-norm LayerNorm eps slip (README mutation study)."""
    meta, inputs, outputs = load_case()
    model = geoadapt.create_backbone("pi3", pretrained=str(WEIGHTS), **meta["config"]).double()
    with torch.no_grad():
        official = model.forward_official(inputs["images"].double())
    for key in OUTPUT_KEYS:
        assert official[key].dtype == torch.float64
        torch.testing.assert_close(official[key], outputs[f"f64.{key}"], **_tolerance(meta, "float64"))


def test_geometry_output_is_in_view_0_frame_with_official_extras(model):
    meta, inputs, outputs = load_case()
    with torch.no_grad():
        output = model(inputs["images"])
    for key in ("local_points", "camera_poses"):
        torch.testing.assert_close(output.extras[key], outputs[key], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(output.extras["conf_logit"], outputs["conf"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(output.conf, 1 + outputs["conf"][..., 0].exp(), rtol=1e-4, atol=1e-4)
    assert output.conf.min() >= 1
    torch.testing.assert_close(output.depth, outputs["local_points"][..., 2], rtol=1e-4, atol=1e-4)
    eye = torch.eye(4).expand(1, 1, 4, 4)
    torch.testing.assert_close(output.world_from_cam[:, :1], eye, rtol=0, atol=1e-5)
    # Official world points mapped into view 0's camera frame are the toolkit's points.
    to_view0 = torch.linalg.inv(outputs["camera_poses"][:, 0].double())
    expected = (torch.einsum("bij,bnhwj->bnhwi", to_view0[:, :3, :3], outputs["points"].double())
                + to_view0[:, None, None, None, :3, 3])
    torch.testing.assert_close(output.points.double(), expected, rtol=1e-4, atol=2e-4)


def test_relative_to_first_view_maps_view_0_to_its_own_local_points():
    poses = torch.eye(4).repeat(1, 2, 1, 1)
    poses[0, 0, :3, 3] = torch.tensor([1.0, 2.0, 3.0])
    local = torch.rand(1, 2, 4, 5, 3)
    world_from_cam, points = relative_to_first_view(poses, local)
    torch.testing.assert_close(points[:, 0], local[:, 0])
    torch.testing.assert_close(points[:, 1], local[:, 1] - torch.tensor([1.0, 2.0, 3.0]))
    torch.testing.assert_close(world_from_cam[0, 1, :3, 3], -torch.tensor([1.0, 2.0, 3.0]))


def test_views_are_permutation_equivariant(model):
    """No reference view: swapping the input views swaps the local points and the confidence."""
    _, inputs, _ = load_case()
    with torch.no_grad():
        forward = model.forward_official(inputs["images"])
        swapped = model.forward_official(inputs["images"][:, [2, 0, 1]])
    torch.testing.assert_close(swapped["local_points"], forward["local_points"][:, [2, 0, 1]], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(swapped["conf"], forward["conf"][:, [2, 0, 1]], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("images, error, match", [
    (torch.rand(1, 2, 3, 70, 97), ValueError, "side W .* multiple of 14"),
    (torch.rand(1, 2, 3, 28, 28) * 255, ValueError, r"\[0, 1\]"),
    (torch.rand(2, 3, 28, 28), ShapeError, "images"),
])
def test_bad_inputs_are_refused_naming_the_problem(model, images, error, match):
    with pytest.raises(error, match=match):
        model(images)


def test_gradient_checkpointing_gives_the_same_gradients():
    torch.manual_seed(0)
    model = geoadapt.create_backbone("pi3_tiny").train()
    images = torch.rand(1, 2, 3, 28, 42)

    def gradient():
        model.zero_grad()
        model(images).points.square().mean().backward()
        return model.decoder[0].attn.qkv.weight.grad.clone()

    plain = gradient()
    model.set_gradient_checkpointing(True)
    torch.testing.assert_close(gradient(), plain, rtol=1e-5, atol=1e-7)
