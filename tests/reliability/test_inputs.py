"""Bad images reaching a backbone: refused with the view and count at fault, cast, or answered correctly."""

import pytest
import torch

import geoadapt

FAMILIES = [("dust3r_tiny", 64), ("vggt_tiny", 56)]


@pytest.fixture(scope="module", params=FAMILIES, ids=[name for name, _ in FAMILIES])
def model_and_side(request):
    name, side = request.param
    return geoadapt.create_backbone(name).eval(), side


def test_nan_pixel_is_refused_naming_the_view_and_count(model_and_side):
    model, side = model_and_side
    images = torch.rand(1, 2, 3, side, side)
    images[0, 1, 0, 3, 4] = float("nan")
    images[0, 1, 2, 5, 6] = float("nan")
    with pytest.raises(ValueError, match=r"images holds NaN or inf pixel values \(view 1: 2 of"):
        model(images)


def test_inf_pixel_is_refused(model_and_side):
    model, side = model_and_side
    images = torch.rand(1, 2, 3, side, side)
    images[0, 0, 1, 0, 0] = float("inf")
    with pytest.raises(ValueError, match=r"view 0: 1 of"):
        model(images)


def test_images_out_of_range_name_the_values_seen(model_and_side):
    model, side = model_and_side
    with pytest.raises(ValueError, match=r"values in \[0, 1\], got values in \[.*\]; divide 0..255"):
        model(torch.rand(1, 2, 3, side, side) * 255)


@pytest.mark.parametrize("dtype", [torch.float64, torch.bfloat16])
def test_float64_and_bfloat16_images_are_cast_to_the_weights_dtype(model_and_side, dtype):
    model, side = model_and_side
    images = torch.rand(1, 2, 3, side, side)
    with torch.no_grad():
        expected = model(images.to(dtype).float()).points  # the same values, given as float32
        points = model(images.to(dtype)).points
    assert points.dtype == torch.float32
    assert torch.equal(points, expected)


@pytest.mark.parametrize("value", [0.0, 1.0, 0.5], ids=["black", "saturated", "constant"])
def test_black_saturated_and_constant_frames_give_finite_outputs(model_and_side, value):
    model, side = model_and_side
    with torch.no_grad():
        output = model(torch.full((1, 2, 3, side, side), value))
    assert torch.isfinite(output.points).all() and torch.isfinite(output.conf).all()
