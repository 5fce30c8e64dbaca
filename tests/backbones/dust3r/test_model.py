"""Dust3rBackbone: parity with the official golden cases, both-orders pass, injection sites, bad input."""

import copy

import pytest
import torch

import geoadapt
from geoadapt.backbone_base import FeatureInjector
from geoadapt.backbones.dust3r import Dust3rBackbone
from geoadapt.checks import ShapeError

from .golden import OUTPUT_KEYS, assert_close, load_case, unit_images

CASES = ("golden_linear_tiny", "golden_dpt_tiny")


@pytest.fixture(scope="module", params=CASES)
def case(request, reference_dir):
    return load_case(reference_dir, request.param)


def _official(model, inputs, dtype=torch.float32):
    model = copy.deepcopy(model).to(dtype) if dtype != torch.float32 else model
    with torch.no_grad():
        res1, res2 = model.forward_official(inputs["view1.img"].to(dtype), inputs["view2.img"].to(dtype))
    return {"view1.pts3d": res1["pts3d"], "view1.conf": res1["conf"], "view2.conf": res2["conf"],
            "view2.pts3d_in_other_view": res2["pts3d_in_other_view"]}


def test_float32_matches_official(case):
    """The public forward on the uint8 sources / 255 against the official float32 outputs."""
    meta, model, _, inputs, outputs = case
    tol = meta["recommended_tolerance"]["float32"]["atol"]
    images = unit_images(inputs)
    with torch.no_grad():
        out = model(images)
    assert isinstance(out, geoadapt.GeometryOutput)
    assert out.points.shape == (*images.shape[:2], *images.shape[-2:], 3) and out.points.dtype == torch.float32
    for key, (view, name) in OUTPUT_KEYS.items():
        value = out.points[:, view] if name.startswith("pts3d") else out.conf[:, view]
        assert_close(value, outputs[key], tol, key)


def test_float64_matches_official_strictly(case):
    meta, model, _, inputs, outputs = case
    tol = meta["recommended_tolerance"]["float64"]["atol"]
    for key, value in _official(model, inputs, torch.float64).items():
        assert value.dtype == torch.float64
        assert_close(value, outputs[f"f64.{key}"], tol, key)


def test_intermediates_match_official(case):
    _, model, _, inputs, outputs = case
    with torch.no_grad():
        tokens, grid = model.encode(torch.cat((inputs["view1.img"], inputs["view2.img"])))
        lists = model.decode(*tokens.chunk(2), grid, grid)
        raws = [head.raw(tokens_list, tuple(inputs["view1.img"].shape[-2:]))
                for head, tokens_list in zip((model.downstream_head1, model.downstream_head2), lists)]
    assert (grid[0] * grid[1], 2) == tuple(outputs["intermediate.enc_pos1"].shape[1:])
    depth = model.dust3r_config.dec_depth
    assert len(lists[0]) == len(lists[1]) == depth + 1
    for view, tokens_list in zip((1, 2), lists):
        for index, value in enumerate(tokens_list):
            assert_close(value, outputs[f"intermediate.dec{view}_{index}"], 1e-4, f"dec{view}_{index}")
        assert_close(raws[view - 1], outputs[f"intermediate.head{view}_raw"], 1e-4, f"head{view}_raw")


@pytest.fixture(scope="module")
def linear_case(reference_dir):
    return load_case(reference_dir, "golden_linear_tiny")


def test_forward_on_unit_images_equals_forward_official(linear_case):
    _, model, _, inputs, _ = linear_case
    images = unit_images(inputs)
    with torch.no_grad():
        out = model(images)
    assert isinstance(out, geoadapt.GeometryOutput)
    assert out.points.shape == (*images.shape[:2], *images.shape[-2:], 3)
    expected = _official(model, inputs)
    assert torch.equal(out.points[:, 0], expected["view1.pts3d"])
    assert torch.equal(out.points[:, 1], expected["view2.pts3d_in_other_view"])
    assert torch.equal(out.conf[:, 0], expected["view1.conf"])
    assert torch.equal(out.conf[:, 1], expected["view2.conf"])
    assert (out.conf >= 1).all()


def test_both_orders_share_the_encoder_and_match_two_passes(linear_case):
    _, model, _, inputs, _ = linear_case
    images = unit_images(inputs)
    with torch.no_grad():
        forward, reverse = model.forward_both_orders(images)
        separate_forward, separate_reverse = model(images), model(images.flip(1))
    for got, want in ((forward, separate_forward), (reverse, separate_reverse)):
        torch.testing.assert_close(got.points, want.points, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(got.conf, want.conf, rtol=1e-5, atol=1e-5)


@pytest.fixture(scope="module")
def tiny():
    return geoadapt.create_backbone("dust3r_tiny")


@pytest.mark.parametrize("size", [(32, 48), (48, 16), (80, 112)])
@pytest.mark.parametrize("batch", [1, 3])
def test_any_multiple_of_the_patch_size_works(tiny, size, batch):
    images = torch.rand(batch, 2, 3, *size)
    with torch.no_grad():
        out = tiny(images)
    assert out.points.shape == (batch, 2, *size, 3) and out.conf.shape == (batch, 2, *size)
    # A batch is a set of independent pairs.
    with torch.no_grad():
        first = tiny(images[:1])
    torch.testing.assert_close(out.points[:1], first.points, rtol=1e-5, atol=1e-5)


def test_view_1_does_not_see_view_0_updated_tokens(tiny):
    """Changing the first decoder's blocks must not change view 1's output (asymmetric, previous-layer tokens)."""
    images = torch.rand(1, 2, 3, 32, 32)
    with torch.no_grad():
        before = tiny(images)
        saved = tiny.dec_blocks[-1].mlp.fc2.bias.clone()
        tiny.dec_blocks[-1].mlp.fc2.bias.add_(1.0)
        after = tiny(images)
        tiny.dec_blocks[-1].mlp.fc2.bias.copy_(saved)
    assert torch.equal(before.points[:, 1], after.points[:, 1])
    assert not torch.equal(before.points[:, 0], after.points[:, 0])


def test_injection_sites_are_decoder_embed_then_every_block(tiny):
    sites = tiny.injection_sites()
    depth = tiny.dust3r_config.dec_depth
    assert [s.name for s in sites] == ["decoder_embed"] + [f"dec_blocks.{i}" for i in range(depth)]
    assert [s.block for s in sites] == [None] + list(range(depth))
    assert [s.index for s in sites] == list(range(depth + 1))
    assert {s.dim for s in sites} == {tiny.dust3r_config.dec_embed_dim}


class _Recorder(FeatureInjector):
    """Adds ``scale * mean image`` at every site and records the calls."""

    def __init__(self, scale):
        super().__init__()
        self.scale = scale
        self.calls = []

    def encode(self, images, grid):
        return images.mean(dim=(1, 2, 3))

    def inject(self, site, tokens, encoded, stream):
        self.calls.append((site.index, stream, tuple(tokens.shape)))
        return tokens + self.scale * encoded[:, None, None]


def _outputs_without_and_with(injector, images):
    """A fresh dust3r_tiny's outputs on ``images`` before and after attaching ``injector``."""
    model = geoadapt.create_backbone("dust3r_tiny")
    with torch.no_grad():
        plain = model(images)
        model.add_injector("adapter", injector)
        return model, plain, model(images)


def test_injector_is_called_at_every_site_of_both_streams():
    images = torch.rand(2, 2, 3, 32, 48)
    model, plain, zero = _outputs_without_and_with(_Recorder(0.0), images)
    calls = list(model.adapter.calls)
    model.adapter.scale = 0.5
    with torch.no_grad():
        shifted = model(images)
    assert torch.equal(plain.points, zero.points) and torch.equal(plain.conf, zero.conf)
    sites = len(model.injection_sites())
    assert calls == [(i, s, (2, 6, 64)) for i in range(sites) for s in (0, 1)]
    assert not torch.allclose(plain.points, shifted.points)


def test_injection_after_the_last_block_changes_only_its_own_stream():
    """The last block's injected tokens go (through dec_norm) into their own head only; no later block reads them."""

    class LastOnly(_Recorder):
        def inject(self, site, tokens, encoded, stream):
            return tokens + 1.0 if site.block == 1 and stream == 1 else tokens

    _, plain, injected = _outputs_without_and_with(LastOnly(0.0), torch.rand(1, 2, 3, 32, 32))
    assert torch.equal(plain.points[:, 0], injected.points[:, 0])
    assert not torch.equal(plain.points[:, 1], injected.points[:, 1])


def test_freeze_encoder_matches_official_choice():
    model = geoadapt.create_backbone("dust3r_tiny", freeze="encoder")
    frozen = {name for name, p in model.named_parameters() if not p.requires_grad}
    assert "mask_token" in frozen and "patch_embed.proj.weight" in frozen and "enc_blocks.1.mlp.fc2.bias" in frozen
    assert "enc_norm.weight" not in frozen and "decoder_embed.weight" not in frozen


def test_heads_stay_float32_under_autocast(tiny):
    images = torch.rand(1, 2, 3, 32, 32)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = tiny(images)
    assert out.points.dtype == torch.float32 and out.conf.dtype == torch.float32


@pytest.mark.parametrize("images, error, words", [
    (torch.rand(1, 3, 3, 32, 32), ShapeError, "exactly 2 views"),
    (torch.rand(1, 2, 3, 32, 40), ValueError, "multiple of 16"),
    (torch.rand(1, 2, 4, 32, 32), ShapeError, "3 (RGB) channels"),
    (torch.randint(0, 255, (1, 2, 3, 32, 32), dtype=torch.uint8), TypeError, "floating-point"),
    (torch.rand(1, 2, 3, 32, 32) * 255, ValueError, "[0, 1]"),
    (torch.rand(1, 2, 3, 32, 32) * 2 - 1, ValueError, "[0, 1]"),
    (torch.rand(2, 3, 32, 32), ShapeError, "[B, S, C, H, W]"),
])
def test_bad_input_is_named(tiny, images, error, words):
    with pytest.raises(error, match=r".*" + r".*".join(map(__import__("re").escape, [words]))):
        tiny(images)
    with pytest.raises(error):
        tiny.forward_both_orders(images)


def test_the_tiny_preset_is_a_small_linear_head_dust3r(tiny):
    assert isinstance(tiny, Dust3rBackbone) and tiny.family == "dust3r" and tiny.patch_size == 16
    assert tiny.config["enc_embed_dim"] == 96 and tiny.config["head_type"] == "linear"


def test_forward_official_accepts_views_of_different_sizes(tiny):
    img1, img2 = torch.rand(1, 3, 32, 48) * 2 - 1, torch.rand(1, 3, 48, 32) * 2 - 1
    with torch.no_grad():
        res1, res2 = tiny.forward_official(img1, img2)
    assert list(res1) == ["pts3d", "conf"] and list(res2) == ["conf", "pts3d_in_other_view"]
    assert res1["pts3d"].shape == (1, 32, 48, 3) and res2["pts3d_in_other_view"].shape == (1, 48, 32, 3)


def test_gradients_reach_every_used_parameter():
    model = geoadapt.create_backbone("dust3r_tiny_dpt").train()
    forward, reverse = model.forward_both_orders(torch.rand(1, 2, 3, 32, 32))
    (forward.points.sum() + reverse.conf.log().sum()).backward()
    # mask_token is a CroCo leftover; refinenet4.resConfUnit1 gets no input in the official DPT either.
    unused = {name for name, p in model.named_parameters() if p.grad is None}
    assert unused == {"mask_token"} | {f"downstream_head{h}.dpt.scratch.refinenet4.resConfUnit1.conv{c}.{kind}"
                                       for h in (1, 2) for c in (1, 2) for kind in ("weight", "bias")}
