"""VGGTBackbone on a second tiny architecture built from its config: shapes, conventions, consistency,
injection sites, memory options and bad input."""

import pytest
import torch

import geoadapt
from geoadapt.backbone_base import FeatureInjector
from geoadapt.backbones.vggt.pose_encoding import pose_encoding_to_extri_intri
from geoadapt.backbones.vggt.unproject import depth_to_world_points
from geoadapt.checks import ShapeError

# Other sizes than the golden case everywhere: widths, depths, heads, registers, DPT channels and layers, tracker.
SMALL = {
    "img_size": 28, "embed_dim": 48,
    "patch_embed": {"depth": 1, "num_heads": 3, "mlp_ratio": 2.0, "num_register_tokens": 1},
    "aggregator": {"depth": 4, "num_heads": 3, "mlp_ratio": 2.0, "num_register_tokens": 3,
                   "cached_layer_indices": [1, 3]},
    "camera_head": {"trunk_depth": 1, "num_heads": 2, "num_iterations": 3},
    "depth_head": {"features": 8, "out_channels": [4, 8, 12, 16], "intermediate_layer_idx": [0, 1, 2, 3]},
    "point_head": {"features": 8, "out_channels": [4, 8, 8, 12], "intermediate_layer_idx": [1, 1, 2, 3]},
    "track_head": {"features": 8, "hidden_size": 16, "tracker_depth": 1, "tracker_num_heads": 2,
                   "num_virtual_tracks": 4, "corr_levels": 2, "corr_radius": 1, "iters": 2,
                   "feature_extractor": {"features": 8, "out_channels": [4, 4, 8, 8],
                                         "intermediate_layer_idx": [0, 1, 2, 3]}},
}
B, S, H, W = 2, 4, 28, 42


def _perturbed(model, seed=0):
    """Fresh init makes the camera / register slots almost equal (std 1e-6) and LayerScale 0.01 mutes the blocks;
    noise on every parameter gives a model whose outputs depend on all of its parts."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.add_(0.1 * torch.randn(parameter.shape, generator=generator))
    return model


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return _perturbed(geoadapt.create_backbone("vggt", **SMALL))


@pytest.fixture
def images():
    return torch.rand(B, S, 3, H, W)


def test_output_shapes_and_extras(model, images):
    query = torch.rand(B, 5, 2) * torch.tensor([W - 1.0, H - 1.0])
    with torch.no_grad():
        out = model(images, query_points=query)
    assert out.points.shape == (B, S, H, W, 3) and out.conf.shape == (B, S, H, W)
    assert out.depth.shape == (B, S, H, W) and out.depth_conf.shape == (B, S, H, W)
    assert out.world_from_cam.shape == (B, S, 4, 4) and out.intrinsics.shape == (B, S, 3, 3)
    assert (out.depth > 0).all() and (out.conf > 1).all() and (out.depth_conf > 1).all()
    assert out.extras["pose_enc"].shape == (B, S, 9) and len(out.extras["pose_enc_list"]) == 3
    assert out.extras["track"].shape == (B, S, 5, 2) and len(out.extras["track_list"]) == 2
    assert out.extras["vis"].shape == (B, S, 5) and out.extras["conf"].shape == (B, S, 5)
    assert torch.equal(out.extras["track"][:, 0], query)
    assert sum(p.numel() for p in model.parameters()) > 0 and model.config["aggregator"]["depth"] == 4


def test_world_from_cam_inverts_the_official_extrinsics(model, images):
    with torch.no_grad():
        official = model.forward_official(images)
        out = model(images)
    cam_from_world, intrinsics = pose_encoding_to_extri_intri(official["pose_enc"], (H, W))
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(B, S, 1, 4)
    product = out.world_from_cam @ torch.cat([cam_from_world, bottom], dim=-2)
    torch.testing.assert_close(product, torch.eye(4).expand(B, S, 4, 4), rtol=0, atol=1e-5)
    torch.testing.assert_close(out.intrinsics, intrinsics)
    assert torch.equal(out.points, official["world_points"]) and torch.equal(out.depth, official["depth"][..., 0])
    assert out.intrinsics[0, 0, 0, 2] == W / 2 and out.intrinsics[0, 0, 1, 2] == H / 2


def test_samples_are_independent_and_frames_chunking_changes_nothing(model, images):
    with torch.no_grad():
        batched = model.forward_official(images)
        single = model.forward_official(images[1:])
        model.frames_chunk_size = 1
        chunked = model.forward_official(images)
        model.frames_chunk_size = 8
    for key in ("depth", "world_points", "world_points_conf", "pose_enc"):
        torch.testing.assert_close(single[key][0], batched[key][1], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(chunked[key], batched[key], rtol=1e-5, atol=1e-5)


def test_frame_zero_is_the_reference_and_other_frames_are_exchangeable(model, images):
    order = [0, 2, 1, 3]
    with torch.no_grad():
        out = model.forward_official(images)
        swapped = model.forward_official(images[:, order])
    for key in ("depth", "world_points", "pose_enc"):
        torch.testing.assert_close(swapped[key], out[key][:, order], rtol=1e-4, atol=1e-5)
    with torch.no_grad():
        other_reference = model.forward_official(images[:, [1, 0, 2, 3]])
    assert not torch.allclose(other_reference["depth"][:, 1], out["depth"][:, 0], atol=1e-4)


def test_forward_both_orders_is_the_pair_contract(model):
    pair = torch.rand(1, 2, 3, H, W)
    with torch.no_grad():
        forward, reverse = model.forward_both_orders(pair)
        direct = model(pair)
        flipped = model(pair.flip(1))
    torch.testing.assert_close(forward.points, direct.points, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(reverse.points, flipped.points, rtol=1e-5, atol=1e-5)
    assert reverse.world_from_cam.shape == (1, 2, 4, 4)
    torch.testing.assert_close(forward.extras["pose_enc"], direct.extras["pose_enc"], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(reverse.extras["pose_enc_list"][-1], flipped.extras["pose_enc"], rtol=1e-5, atol=1e-5)


def test_unbatched_input_gets_a_batch_dimension(model, images):
    with torch.no_grad():
        out = model.forward_official(images[0])
    assert out["depth"].shape == (1, S, H, W, 1) and out["images"].shape == (1, S, 3, H, W)


class Recorder(FeatureInjector):
    """Adds ``offset`` to the patch tokens at every site and records what it saw."""

    def __init__(self, offset=0.0):
        super().__init__()
        self.offset, self.seen, self.encoded_shape = offset, [], None

    def encode(self, images, grid):
        self.encoded_shape = (tuple(images.shape), grid)
        return images.mean()

    def inject(self, site, tokens, encoded, stream):
        self.seen.append((site.index, site.block, tuple(tokens.shape), stream))
        return tokens + self.offset


def test_injection_sites_see_patch_tokens_only_and_identity_is_bit_exact(images):
    torch.manual_seed(1)
    model = geoadapt.create_backbone("vggt", **SMALL)
    sites = model.injection_sites()
    assert [(s.name, s.block, s.dim) for s in sites] == [(f"aggregator.global_blocks.{i}", i, 48) for i in range(4)]
    with torch.no_grad():
        reference = model.forward_official(images)
    recorder = Recorder()
    model.add_injector("recorder", recorder)
    with torch.no_grad():
        same = model.forward_official(images)
    for key in ("depth", "world_points", "pose_enc"):
        assert torch.equal(same[key], reference[key])
    assert recorder.encoded_shape == ((B * S, 3, H, W), (2, 3))
    assert recorder.seen == [(i, i, (B * S, 6, 48), 0) for i in range(4)]
    recorder.offset = 0.5
    with torch.no_grad():
        shifted = model.forward_official(images)
    assert not torch.allclose(shifted["depth"], reference["depth"])


def test_frame_and_global_sites_share_the_layer_index(images):
    model = geoadapt.create_backbone("vggt", injection_after=("frame", "global"), **SMALL)
    sites = model.injection_sites()
    assert [s.block for s in sites] == [0, 0, 1, 1, 2, 2, 3, 3]
    assert [s.name.split(".")[1] for s in sites[:2]] == ["frame_blocks", "global_blocks"]
    recorder = Recorder()
    model.add_injector("recorder", recorder)
    with torch.no_grad():
        model(images)
    assert [seen[0] for seen in recorder.seen] == list(range(8))
    assert {seen[2] for seen in recorder.seen} == {(B * S, 6, 48)}


def test_gradient_checkpointing_gives_the_same_gradients(images):
    torch.manual_seed(2)
    model = geoadapt.create_backbone("vggt", **SMALL).train()
    grads = []
    for enabled in (False, True):
        model.zero_grad()
        model.set_gradient_checkpointing(enabled)
        out = model(images[:1, :2])
        (out.points.square().mean() + out.depth.mean()).backward()
        grads.append([p.grad.clone() for p in model.aggregator.parameters() if p.grad is not None])
    assert len(grads[0]) == len(grads[1]) > 0
    for plain, checkpointed in zip(*grads):
        torch.testing.assert_close(checkpointed, plain, rtol=1e-4, atol=1e-6)


def test_caller_autocast_runs_the_aggregator_in_bf16_and_the_heads_in_float32(model, images):
    with torch.no_grad():
        reference = model.forward_official(images[:1, :2])
        with torch.autocast("cpu", dtype=torch.bfloat16):
            mixed = model.forward_official(images[:1, :2])
    assert mixed["depth"].dtype == torch.float32 and mixed["pose_enc"].dtype == torch.float32
    assert not torch.equal(mixed["depth"], reference["depth"])  # the aggregator's matmuls did run in bf16
    torch.testing.assert_close(mixed["depth"], reference["depth"], rtol=0.1, atol=0.1)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="bf16 autocast of the aggregator applies on CUDA only")
def test_bf16_autocast_on_cuda_keeps_heads_in_float32(model, images):
    cuda_model = geoadapt.create_backbone("vggt", **SMALL).cuda()
    cuda_model.load_state_dict(model.state_dict())
    with torch.no_grad():
        out = cuda_model(images.cuda())
    assert out.points.dtype == torch.float32 and out.world_from_cam.dtype == torch.float32


def test_without_point_head_points_come_from_depth_and_cameras(images):
    model = geoadapt.create_backbone("vggt", enable_point=False, **SMALL)
    assert model.point_head is None and not any(k.startswith("point_head") for k in model.state_dict())
    with torch.no_grad():
        out = model(images)
    cam_from_world, _ = pose_encoding_to_extri_intri(out.extras["pose_enc"], (H, W))
    expected = depth_to_world_points(out.depth, cam_from_world, out.intrinsics)[0]
    torch.testing.assert_close(out.points, expected)
    assert torch.equal(out.conf, out.depth_conf)


@pytest.mark.parametrize("bad, error, match", [
    (torch.rand(1, 0, 3, 28, 42), ShapeError, "at least 1 view"),
    (torch.rand(1, 2, 3, 30, 42), ValueError, "14"),
    (torch.rand(1, 2, 4, 28, 42), ShapeError, "3 \\(RGB\\) channels"),
    (torch.rand(1, 2, 3, 28, 42) * 255, ValueError, "divide 0..255"),
    (torch.randint(0, 255, (1, 2, 3, 28, 42), dtype=torch.uint8), TypeError, "floating-point"),
])
def test_bad_images_raise_clear_errors(model, bad, error, match):
    with pytest.raises(error, match=match):
        model(bad)


def test_bad_query_points_and_missing_track_head(model, images):
    with pytest.raises(ShapeError, match="query_points"):
        model(images, query_points=torch.rand(B, 5, 3))
    no_track = geoadapt.create_backbone("vggt", enable_track=False, **SMALL)
    assert not any(k.startswith("track_head") for k in no_track.state_dict())
    with pytest.raises(ValueError, match="no track head"):
        no_track(images, query_points=torch.rand(B, 5, 2))


@pytest.mark.parametrize("change, match", [
    ({"aggregator": {"dept": 3}}, "unknown VGGT config.aggregator key 'dept'"),
    ({"depth_head": {"dim_in": 64}}, "2 \\* embed_dim"),
    ({"aggregator": {"aa_order": ["frame", "frame"]}}, "aa_order"),
    ({"patch_embed": {"embed_dim": 32}}, "patch_embed.embed_dim"),
    ({"point_head": {"intermediate_layer_idx": [0, 1, 2, 9]}}, "intermediate_layer_idx"),
    ({"enable_point": False, "enable_depth": False}, "point head"),
    ({"frames_chunk_size": 0}, "frames_chunk_size"),
    ({"depth_head": {"out_channels": [6, 8, 8, 12]}}, "multiples of 4"),
])
def test_bad_configs_name_the_key_at_fault(change, match):
    config = {**SMALL, **change} if not any(k in SMALL for k in change) else {
        **SMALL, **{k: {**SMALL.get(k, {}), **v} for k, v in change.items()}}
    with pytest.raises(ValueError, match=match):
        geoadapt.create_backbone("vggt", **config)


@pytest.mark.parametrize("aggregator, patch_embed, schedule", [
    ({"aa_order": ["global", "frame"], "aa_block_size": 2}, {},
     [("global", 0), ("global", 1), ("frame", 0), ("frame", 1), ("global", 2), ("global", 3), ("frame", 2),
      ("frame", 3)]),
    ({"rope_freq": -1, "qk_norm": False, "init_values": 0}, {"type": "conv"}, None),
])
def test_aggregator_variants_build_and_run(aggregator, patch_embed, schedule, images):
    config = {**SMALL, "aggregator": {**SMALL["aggregator"], **aggregator},
              "patch_embed": {**SMALL["patch_embed"], **patch_embed}}
    model = geoadapt.create_backbone("vggt", injection_after=("frame", "global"), **config)
    if schedule is not None:
        assert model.aggregator.schedule() == schedule
        assert [(s.name.split(".")[1][:-len("_blocks")], s.block) for s in model.injection_sites()] == schedule
    else:
        keys = model.state_dict()
        assert "aggregator.patch_embed.proj.weight" in keys and "aggregator.patch_embed.cls_token" not in keys
        assert not any(".ls1." in k or "q_norm" in k for k in keys if k.startswith("aggregator.frame_blocks"))
    with torch.no_grad():
        out = model(images[:1, :3])
    assert out.points.shape == (1, 3, H, W, 3) and torch.isfinite(out.points).all()
