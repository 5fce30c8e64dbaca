"""predict_window: one window of frames as a WindowScene, from a pair model (pairs + alignment) or a multi-view one."""

import numpy as np
import pytest
import torch

import geoadapt
from geoadapt.data.synthetic.colon import render_colon_sequence
from geoadapt.eval.metrics import ate_sim3
from geoadapt.predict.windows import WindowSettings, predict_window


@pytest.fixture(scope="module")
def clip():
    return render_colon_sequence(0, 6, 128, 128)


def test_pair_window_recovers_exact_geometry(clip, oracle_pairs):
    scene = predict_window(oracle_pairs(clip), torch.from_numpy(clip.images).permute(0, 3, 1, 2),
                           WindowSettings(niter=30, graph="swin-2"))
    assert scene.depth.shape == (6, 128, 128) and scene.points.shape == (6, 128, 128, 3)
    torch.testing.assert_close(scene.world_from_cam[0], torch.eye(4), atol=1e-5, rtol=0)
    path = np.linalg.norm(np.diff(clip.world_from_cam[:, :3, 3], axis=0), axis=1).sum()
    assert ate_sim3(scene.world_from_cam.double(), clip.world_from_cam) < 0.01 * path
    # One scale for the whole window: depth over true depth is the same constant in every frame.
    ratio = (scene.depth / torch.from_numpy(clip.depth).clamp_min(1e-3)).flatten(1).median(1).values
    assert float(ratio.max() / ratio.min()) < 1.02
    # The reference: window units per unit of the model's own depth (the oracle's is the true depth).
    assert scene.reference == pytest.approx(float(ratio.median()), rel=0.01)
    focal = float(clip.K[0, 0, 0])
    assert torch.allclose(scene.focal, torch.tensor(focal), rtol=0.03)


def test_pair_window_with_the_bundled_model(clip):
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()
    scene = predict_window(model, torch.from_numpy(clip.images).permute(0, 3, 1, 2), WindowSettings(niter=30))
    assert (scene.depth > 0).float().mean() > 0.99 and torch.isfinite(scene.points).all()
    assert scene.focal.shape == (6,) and (scene.focal > 0).all()


def test_multi_view_window_is_one_pass():
    torch.manual_seed(0)
    model = geoadapt.create_backbone("vggt_tiny").eval()
    calls = []
    model.register_forward_hook(lambda module, args, output: calls.append(args[0].shape))
    scene = predict_window(model, torch.rand(5, 3, 56, 56), WindowSettings())
    assert calls == [(1, 5, 3, 56, 56)]
    assert scene.depth.shape == (5, 56, 56) and scene.world_from_cam.shape == (5, 4, 4)


@pytest.mark.parametrize("options, message", [({"graph": "swin-0"}, "window K must be >= 1"), ({"graph": "ring-2"}, "graph must be"),
                                              ({"stride": 0}, "stride"), ({"niter": -1}, "niter")])
def test_bad_settings(options, message):
    with pytest.raises(ValueError, match=message):
        WindowSettings(**options)
