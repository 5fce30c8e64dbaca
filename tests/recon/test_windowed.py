import pytest
import torch

import geoadapt.recon.windowed as windowed
from geoadapt.recon import PairEdge, make_pair_graph, synthetic_scene, windowed_align, windowed_pair_graph

SIZE = {"height": 12, "width": 16, "focal": 14.0}


def test_windowed_alignment_recovers_a_long_sequence():
    pairs = windowed_pair_graph(10, window=5, overlap=2)
    scene = synthetic_scene(10, pairs, seed=3, **SIZE)
    rec = windowed_align(scene.edges, window=5, overlap=2, niter=40)
    errors = scene.errors(rec.world_from_cam, rec.depth, rec.focal, rec.points)
    assert errors["ate"] < 0.05, errors
    assert errors["rot_deg"] < 2.0, errors  # windows are chained, so rotation drift accumulates
    assert errors["depth_abs_rel"] < 0.03, errors
    assert torch.allclose(rec.world_from_cam[0], torch.eye(4), atol=1e-5)
    assert sorted(rec.pairs) == sorted(pairs) and rec.world_from_pair.shape == (len(pairs), 4, 4)


def test_edges_held_at_once_do_not_grow_with_the_sequence(monkeypatch):
    held = []
    real = windowed.global_align

    def recording(edges, **options):
        held.append(edges.num_edges * edges.pts_i[0].numel())  # floats of one point map set in memory at once
        return real(edges, **{**options, "niter": 0})

    monkeypatch.setattr(windowed, "global_align", recording)
    peaks = []
    for frames in (5, 10, 20):
        held.clear()
        scene = synthetic_scene(frames, windowed_pair_graph(frames, window=4, overlap=1), seed=0, **SIZE)
        windowed_align(scene.edges, window=4, overlap=1)
        peaks.append(max(held))
    assert peaks[0] == peaks[1] == peaks[2]  # one window's edges, whatever the length


def test_a_window_without_connecting_edges_is_named():
    # Windows (0..5) and (4..9). Without (5, 6), frames 4, 5 and 6..9 connect only through (3, 7), which lies in
    # no window: the whole graph is connected, window 1 is not.
    pairs = [p for p in make_pair_graph(10, "swin-1") if set(p) != {5, 6}] + [(3, 7), (7, 3)]
    scene = synthetic_scene(10, pairs, **SIZE)
    with pytest.raises(ValueError, match=r"window 1 \(frames 4\.\.9\): the pair graph is disconnected"):
        windowed_align(scene.edges, window=6, overlap=2, niter=0)
