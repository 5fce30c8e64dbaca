import pytest
import torch

from geoadapt.checks import ShapeError
from geoadapt.recon import PairEdge, stack_edges


def _edge(i, j, height=4, width=5):
    return PairEdge(i, j, torch.rand(height, width, 3) + 1, torch.rand(height, width, 3) + 1,
                          torch.rand(height, width) + 1, torch.rand(height, width) + 1)


def test_stacks_dataclasses_and_dicts_alike():
    edges = [_edge(0, 1), vars(_edge(1, 2))]
    stack = stack_edges(edges)
    assert stack.num_frames == 3 and stack.num_edges == 2 and stack.image_size == (4, 5)
    assert stack.pts_i.shape == (2, 4, 5, 3) and stack.conf_j.shape == (2, 4, 5)
    assert stack.pairs() == [(0, 1), (1, 2)]
    assert torch.equal(stack.pts_j[1], edges[1]["pts_j"])


def test_mismatched_shapes_name_the_edge_and_field():
    edges = [_edge(0, 1), _edge(1, 2, width=6)]
    with pytest.raises(ShapeError, match=r"edges\[1\]\.pts_i .*same image size"):
        stack_edges(edges)
    bad = _edge(0, 1)
    bad.conf_j = torch.ones(4, 5, 1)
    with pytest.raises(ShapeError, match=r"edges\[0\]\.conf_j"):
        stack_edges([bad])


def test_disconnected_graph_is_refused_with_its_components():
    with pytest.raises(ValueError, match=r"disconnected \(2 components: \{0, 1\}; \{2, 3\}\)"):
        stack_edges([_edge(0, 1), _edge(2, 3)])


def test_frames_without_edges_are_refused():
    with pytest.raises(ValueError, match=r"frames \[3\] appear in no edge"):
        stack_edges([_edge(0, 1), _edge(1, 2)], num_frames=4)


@pytest.mark.parametrize("change, error, message", [
    (lambda e: setattr(e, "j", 0), ValueError, "with itself"),
    (lambda e: setattr(e, "i", -1), ValueError, "non-negative int"),
    (lambda e: setattr(e, "conf_i", torch.zeros(4, 5)), ValueError, "must be > 0"),
    (lambda e: e.pts_j.__setitem__((0, 0, 0), float("nan")), ValueError, "NaN"),
    (lambda e: setattr(e, "pts_i", torch.ones(4, 5, 3, dtype=torch.long)), TypeError, "floating-point"),
])
def test_bad_edge_values_are_explained(change, error, message):
    edge = _edge(0, 1)
    change(edge)
    with pytest.raises(error, match=message):
        stack_edges([edge])


def test_missing_key_and_wrong_container():
    edge = vars(_edge(0, 1))
    del edge["conf_i"]
    with pytest.raises(KeyError, match="conf_i"):
        stack_edges([edge])
    with pytest.raises(ValueError, match="empty"):
        stack_edges([])
    with pytest.raises(TypeError, match="list of PairEdge"):
        stack_edges(vars(_edge(0, 1)))
