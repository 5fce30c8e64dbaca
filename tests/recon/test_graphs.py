import pytest

from geoadapt.recon import frame_windows, make_pair_graph, windowed_pair_graph


def test_complete_graph_is_every_ordered_pair():
    pairs = make_pair_graph(5, "complete")
    assert len(pairs) == 20 and len(set(pairs)) == 20
    assert set(pairs) == {(i, j) for i in range(5) for j in range(5) if i != j}
    assert make_pair_graph(5, "complete", symmetrize=False) == [(i, j) for i in range(5) for j in range(i + 1, 5)]


def test_sliding_window_pairs_each_frame_with_its_next_k():
    pairs = make_pair_graph(6, "swin-2", symmetrize=False)
    assert pairs == [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 4), (3, 4), (3, 5), (4, 5)]
    cyclic = make_pair_graph(6, "swin-2", symmetrize=False, cyclic=True)
    assert set(cyclic) - set(pairs) == {(0, 4), (0, 5), (1, 5)}
    assert make_pair_graph(6, "swin", symmetrize=False) == make_pair_graph(6, "swin-3", symmetrize=False)


def test_log_window_uses_power_of_two_offsets():
    pairs = make_pair_graph(10, "logwin-3", symmetrize=False)
    assert {j - i for i, j in pairs} == {1, 2, 4}
    assert (0, 4) in pairs and (0, 3) not in pairs and (5, 9) in pairs


def test_one_reference_pairs_the_reference_with_every_frame():
    assert make_pair_graph(4, "oneref-2", symmetrize=False) == [(2, 0), (2, 1), (2, 3)]
    assert sorted(make_pair_graph(4, "oneref")) == sorted([(0, 1), (0, 2), (0, 3), (1, 0), (2, 0), (3, 0)])


@pytest.mark.parametrize("graph, message", [("swin-x", "non-negative integer"), ("star", "must be 'complete'"),
                                            ("complete-3", "must be 'complete'"), ("oneref-7", "out of range"),
                                            ("swin-0", "K must be >= 1")])
def test_bad_graph_names_are_explained(graph, message):
    with pytest.raises(ValueError, match=message):
        make_pair_graph(5, graph)


def test_too_few_frames():
    with pytest.raises(ValueError, match="num_frames"):
        make_pair_graph(1, "complete")


def test_windows_cover_the_sequence_with_the_requested_overlap():
    windows = frame_windows(23, 8, 3)
    assert windows[0][0] == 0 and windows[-1][1] == 23
    assert all(stop - start == 8 for start, stop in windows)
    assert all(prev_stop - start >= 3 for (_, prev_stop), (start, _) in zip(windows, windows[1:]))
    assert frame_windows(5, 8, 3) == [(0, 5)]
    with pytest.raises(ValueError, match="overlap"):
        frame_windows(20, 8, 8)


def test_windowed_pair_graph_grows_linearly_not_quadratically():
    counts = [len(windowed_pair_graph(n, window=8, overlap=2)) for n in (32, 64, 128)]
    # Doubling the sequence roughly doubles the pairs (a complete graph would quadruple them).
    assert 1.8 < counts[1] / counts[0] < 2.2 and 1.8 < counts[2] / counts[1] < 2.2
    assert counts[2] < len(make_pair_graph(128, "complete")) / 10
    assert all(abs(i - j) < 8 for i, j in windowed_pair_graph(32, window=8, overlap=2))
