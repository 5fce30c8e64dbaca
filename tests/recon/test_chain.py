"""WindowChain: windows in their own frames and scales chained back into one world, with honest residuals."""

import math

import pytest
import torch

from geoadapt.geometry import axis_angle_to_matrix, similarity_matrix
from geoadapt.recon import ChainLink, WindowChain, WindowScene, links_summary, synthetic_scene, make_pair_graph


def _truth(frames=8, seed=1):
    scene = synthetic_scene(frames, make_pair_graph(frames, "swin-1"), height=10, width=12, focal=10.0, seed=seed)
    return WindowScene(scene.world_from_cam.float(), scene.depth.float(), scene.focal.float(),
                       scene.points.float(), torch.full_like(scene.depth.float(), 3.0))


def _in_own_frame(scene: WindowScene, window: slice, scale: float, angle: float) -> WindowScene:
    """The frames ``window`` as a window would see them: moved by a similarity, scaled by ``scale``."""
    rotation = axis_angle_to_matrix(torch.tensor([[0.0, angle, 0.3 * angle]]))
    similarity = similarity_matrix(torch.tensor([scale]), rotation, torch.tensor([[1.0, -2.0, 0.5]]))[0]
    part = scene.frames(window)
    poses = similarity @ part.world_from_cam
    poses[:, :3, :3] /= scale
    return WindowScene(poses, scale * part.depth, part.focal, part.points @ similarity[:3, :3].T + similarity[:3, 3],
                       part.conf)


def test_chained_windows_recover_the_world():
    truth = _truth()
    chain = WindowChain(fit_stride=1)
    fresh0, link0, _ = chain.add(0, truth.frames(slice(0, 5)))
    fresh1, link1, world_from_window = chain.add(3, _in_own_frame(truth, slice(3, 8), 2.5, 0.4))
    assert link0 == ChainLink(0, 0, 5, 0, 1.0, 0.0)
    assert (link1.window, link1.start, link1.stop, link1.shared) == (1, 3, 8, 2)
    assert math.isclose(link1.scale, 1 / 2.5, rel_tol=1e-4) and link1.residual < 1e-4
    placed = WindowScene.concatenate([fresh0, fresh1])
    assert placed.world_from_cam.shape == (8, 4, 4)
    torch.testing.assert_close(placed.world_from_cam, truth.world_from_cam, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(placed.depth, truth.depth, atol=1e-4, rtol=1e-4)
    assert math.isclose(float(world_from_window[:3, :3].det()) ** (1 / 3), 1 / 2.5, rel_tol=1e-4)


def test_a_window_that_disagrees_on_its_shared_frames_has_a_large_residual():
    truth = _truth()
    chain = WindowChain(fit_stride=1)
    chain.add(0, truth.frames(slice(0, 5)))
    bad = _in_own_frame(truth, slice(3, 8), 1.0, 0.0)
    bad.points[0] = bad.points[0].flip(0)   # frame 3 seen upside down: no similarity fits both shared frames
    _, link, _ = chain.add(3, bad)
    assert link.residual > 0.05
    summary = links_summary(chain_links := [ChainLink(0, 0, 5, 0, 1.0, 0.0), link], threshold=0.05)
    assert summary["unreliable"] == [1] and summary["max_residual"] == link.residual
    assert len(summary["links"]) == len(chain_links)


def test_state_round_trip_continues_the_chain():
    truth = _truth()
    chain = WindowChain(fit_stride=1)
    chain.add(0, truth.frames(slice(0, 5)))
    restored = WindowChain(fit_stride=1)
    restored.load_state({key: value.clone() for key, value in chain.state().items()})
    window = _in_own_frame(truth, slice(3, 8), 0.7, -0.2)
    expected, link, _ = chain.add(3, window)
    resumed, resumed_link, _ = restored.add(3, window)
    torch.testing.assert_close(resumed.world_from_cam, expected.world_from_cam)
    assert resumed_link == link


@pytest.mark.parametrize("start, count", [(7, 1), (1, 7), (4, 3)], ids=["gap", "before-last-window", "adds-none"])
def test_a_window_must_overlap_and_extend_the_placed_frames(start, count):
    truth = _truth()
    chain = WindowChain()
    chain.add(0, truth.frames(slice(0, 5)))
    chain.add(3, truth.frames(slice(3, 7)))          # placed: 0..6, last window 3..6
    with pytest.raises(ValueError, match=r"frames 3\.\.6\) and add at least one"):
        chain.add(start, truth.frames(slice(0, count)))


def _noisy(scene: WindowScene, generator: torch.Generator, spread: float) -> WindowScene:
    """``scene`` with every pixel's depth off by a random factor (points move along their rays)."""
    factor = torch.exp(spread * torch.randn(scene.depth.shape, generator=generator))
    centres = scene.world_from_cam[:, None, None, :3, 3]
    return WindowScene(scene.world_from_cam, scene.depth * factor, scene.focal,
                       centres + (scene.points - centres) * factor[..., None], scene.conf)


def test_the_scale_does_not_drift_over_many_noisy_windows():
    """40 links whose windows disagree pixel by pixel on their two shared frames: the least-squares scale shrinks at
    every link and the chain collapses; the depth ratio keeps the world's scale."""
    truth, generator = _truth(frames=122, seed=2), torch.Generator().manual_seed(0)
    chain, placed = WindowChain(fit_stride=1), []
    for start in range(0, 120, 3):
        own_scale = 1.0 if start == 0 else 0.5 + start % 7 / 4   # the first window's frame is the world's
        window = _in_own_frame(truth, slice(start, start + 5), own_scale, 0.1 * (start % 5))
        fresh, link, _ = chain.add(start, _noisy(window, generator, spread=0.15))
        placed.append(fresh)
        assert 0.9 < link.scale * own_scale < 1.1
    depth = WindowScene.concatenate(placed).depth
    assert depth.shape[0] == 122
    drift = (depth[-4:].median() / truth.depth[-4:].median()).item()
    assert 0.75 < drift < 1.33


def test_a_link_that_cannot_be_fitted_places_the_window_by_its_first_shared_camera():
    truth = _truth()
    chain = WindowChain(fit_stride=1)
    chain.add(0, truth.frames(slice(0, 5)))
    window = _in_own_frame(truth, slice(3, 8), 2.5, 0.4)
    window.points[:2] = float("nan")            # the shared frames' points are lost; their depth and poses are not
    fresh, link, _ = chain.add(3, window)
    assert math.isclose(link.scale, 1 / 2.5, rel_tol=1e-4)
    torch.testing.assert_close(fresh.world_from_cam, truth.world_from_cam[5:], atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(fresh.depth, truth.depth[5:], atol=1e-4, rtol=1e-4)
    summary = links_summary([ChainLink(0, 0, 5, 0, 1.0, 0.0), link], threshold=0.05)
    assert summary["unreliable"] == [1] and summary["links"][1]["residual"] is None
    assert summary["max_residual"] == 0.0   # no link could be compared


def test_an_older_chain_state_is_refused_with_the_missing_keys():
    chain = WindowChain()
    chain.add(0, _truth().frames(slice(0, 5)))
    state = chain.state()
    del state["held_depth"]
    with pytest.raises(ValueError, match=r"lacks \['held_depth'\]"):
        WindowChain().load_state(state)


def _shrinking(scene: WindowScene, shrink: float) -> WindowScene:
    """``scene`` with each frame's depth scaled by ``shrink ** k`` (k: its place in the window), as a model that
    misjudges forward motion shrinks a window end to end."""
    factor = shrink ** torch.arange(scene.depth.shape[0], dtype=scene.depth.dtype)[:, None, None]
    centres = scene.world_from_cam[:, None, None, :3, 3]
    return WindowScene(scene.world_from_cam, scene.depth * factor, scene.focal,
                       centres + (scene.points - centres) * factor[..., None], scene.conf, scene.reference)


@pytest.mark.parametrize("scale", ["shared", "depth"])
def test_depth_scale_keeps_the_model_units_where_shared_frames_drift(scale):
    truth = _truth(frames=62, seed=3)
    chain, placed = WindowChain(fit_stride=1, scale=scale), []
    for start in range(0, 60, 3):
        own_scale = 1.0 if start == 0 else 0.5 + start % 7 / 4
        window = _in_own_frame(truth, slice(start, start + 5), own_scale, 0.1 * (start % 5))
        window.reference = own_scale     # the model's units are the truth's here
        placed.append(chain.add(start, _shrinking(window, 0.95))[0])
    drift = (WindowScene.concatenate(placed).depth[-5:].median() / truth.depth[-5:].median()).item()
    if scale == "shared":   # every link carries the window's shrink on: 0.95^3 per link
        assert drift < 0.2
    else:
        assert 0.75 < drift < 1.0
