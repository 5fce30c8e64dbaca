"""MASt3R against the official code (golden case), and its GeometryOutput with the descriptors in extras."""

import pytest
import torch

import geoadapt

from .golden import load_case


@pytest.fixture(scope="module")
def model():
    _, kwargs, weights, _, _ = load_case()
    model = geoadapt.create_backbone("mast3r", **kwargs)
    model.load_state_dict(weights, strict=True)
    return model.eval()


def _results(res1, res2, prefix=""):
    return {**{f"{prefix}view1.{key}": value for key, value in res1.items()},
            **{f"{prefix}view2.{key}": value for key, value in res2.items()}}


def _tolerance(meta, precision):
    tolerance = meta["recommended_tolerance"][precision]
    return {"rtol": tolerance["rtol"], "atol": tolerance["atol"]}


def test_float32_outputs_match_the_official_code_in_its_key_order(model):
    meta, _, weights, inputs, outputs = load_case()
    with torch.no_grad():
        res1, res2 = model.forward_official(inputs["view1.img"], inputs["view2.img"])
    assert (list(res1), list(res2)) == (meta["output_keys"]["view1"], meta["output_keys"]["view2"])
    results = _results(res1, res2)
    for key in results:
        torch.testing.assert_close(results[key], outputs[key], **_tolerance(meta, "float32"),
                                   msg=lambda m, key=key: f"{key}: {m}")


def test_float64_outputs_match_the_official_float64_run():
    """The strict check: the only one that catches a LayerNorm eps slip (README mutation study)."""
    meta, kwargs, weights, inputs, outputs = load_case()
    model = geoadapt.create_backbone("mast3r", **kwargs)
    model.load_state_dict(weights, strict=True)
    model = model.double().eval()
    with torch.no_grad():
        results = _results(*model.forward_official(inputs["view1.img"].double(), inputs["view2.img"].double()),
                           prefix="f64.")
    for key, value in results.items():
        torch.testing.assert_close(value, outputs[key], **_tolerance(meta, "float64"),
                                   msg=lambda m, key=key: f"{key}: {m}")


def test_head_inputs_and_raw_maps_match_the_intermediates(model):
    _, _, _, inputs, outputs = load_case()
    with torch.no_grad():
        tokens, grid = model.encode(torch.cat((inputs["view1.img"], inputs["view2.img"])))
        lists = model.decode(*tokens.chunk(2), grid, grid)
        for head, tokens_list in zip((1, 2), lists):
            for index, value in enumerate(tokens_list):
                torch.testing.assert_close(value, outputs[f"intermediate.dec{head}_{index}"], rtol=1e-4, atol=1e-4)
            raw = getattr(model, f"downstream_head{head}").raw(tokens_list, (48, 80))
            torch.testing.assert_close(raw, outputs[f"intermediate.head{head}_raw"], rtol=1e-4, atol=1e-4)


def test_geometry_output_carries_descriptors_for_both_views(model):
    _, _, _, inputs, outputs = load_case()
    images = torch.stack([inputs[f"view{v}.img_uint8_hwc"].permute(0, 3, 1, 2).float() / 255 for v in (1, 2)], 1)
    with torch.no_grad():
        output = model(images)
        forward, reverse = model.forward_both_orders(images)
        flipped = model(images.flip(1))
    assert output.extras["desc"].shape == (2, 2, 48, 80, 24) and output.extras["desc_conf"].shape == (2, 2, 48, 80)
    torch.testing.assert_close(output.points[:, 1], outputs["view2.pts3d_in_other_view"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(output.extras["desc"][:, 0], outputs["view1.desc"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(output.extras["desc_conf"][:, 1], outputs["view2.desc_conf"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(output.extras["desc"].norm(dim=-1), torch.ones(2, 2, 48, 80))
    torch.testing.assert_close(forward.extras["desc"], output.extras["desc"], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(reverse.extras["desc"], flipped.extras["desc"], rtol=1e-4, atol=1e-5)


def test_view_count_and_patch_size_are_checked(model):
    with pytest.raises(ValueError, match="exactly 2 views"):
        model(torch.rand(1, 3, 3, 48, 80))
    with pytest.raises(ValueError, match="multiple of 16"):
        model(torch.rand(1, 2, 3, 48, 70))
