"""WindowChain: windows in their own frames and scales chained back into one world, with honest residuals."""

import math

import pytest
import torch

from geoadapt.geometry import axis_angle_to_matrix, similarity_matrix
from geoadapt.recon import ChainLink, WindowChain, WindowScene, links_summary, synthetic_scene, make_pair_graph


def _truth(frames=8):
    scene = synthetic_scene(frames, make_pair_graph(frames, "swin-1"), height=10, width=12, focal=10.0, seed=1)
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
