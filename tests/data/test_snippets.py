"""Snippet sampling: offsets and strides within sequences only, both orders, collate, flips."""

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from geoadapt.data.sequence import FrameSequence
from geoadapt.data.snippets import SnippetDataset


def _sequence(name, count, height=8, width=10):
    images = np.stack([np.full((height, width, 3), i / 20, np.float32) for i in range(count)])
    poses = np.tile(np.eye(4), (count, 1, 1))
    poses[:, 0, 3] = np.arange(count)
    K = np.tile(np.array([[5.0, 0, 5], [0, 5, 4], [0, 0, 1]]), (count, 1, 1))
    return FrameSequence(name=name, frame_indices=np.arange(count) + 100, images=images, image_size=(height, width),
                         K=K, depth=np.ones((count, height, width), np.float32), world_from_cam=poses)


def test_snippets_never_cross_sequences():
    dataset = SnippetDataset([_sequence("a", 5), _sequence("b", 3)], offsets=(-1, 0, 1))
    assert len(dataset) == 3 + 1
    for item in range(len(dataset)):
        sample = dataset[item]
        assert sample["frame_index"][1] - sample["frame_index"][0] == 1
    assert [dataset[i]["sequence"] for i in range(4)] == ["a", "a", "a", "b"]
    assert dataset[0]["frame_index"].tolist() == [100, 101, 102]
    assert torch.allclose(dataset[0]["images"][:, 0, 0, 0], torch.tensor([0.0, 0.05, 0.1]))


def test_stride_step_and_both_orders():
    dataset = SnippetDataset([_sequence("a", 10)], offsets=(0, 1), stride=3, step=2, both_orders=True)
    centres = [dataset[i]["frame_index"].tolist() for i in range(len(dataset))]
    assert centres[:4] == [[100, 103], [103, 100], [102, 105], [105, 102]]
    assert dataset[1]["offsets"].tolist() == [1, 0]
    assert len(dataset) == 2 * 4  # centres 0, 2, 4, 6 (6 + 3 = 9 is the last frame)


def test_sample_contract_and_default_collate():
    dataset = SnippetDataset([_sequence("a", 4)], offsets=(-1, 0, 1), size=(4, 6))
    batch = next(iter(DataLoader(dataset, batch_size=2)))
    assert batch["images"].shape == (2, 3, 3, 4, 6) and batch["images"].dtype == torch.float32
    assert batch["K"].shape == (2, 3, 3, 3) and batch["K"].dtype == torch.float32
    assert batch["depth"].shape == (2, 3, 4, 6) and batch["world_from_cam"].shape == (2, 3, 4, 4)
    assert batch["offsets"].tolist() == [[-1, 0, 1]] * 2 and batch["sequence"] == ["a", "a"]
    without = SnippetDataset([_sequence("a", 4)], ground_truth=False)[0]
    assert "depth" not in without and "world_from_cam" not in without


def test_flip_probability_one_flips_everything():
    sample = SnippetDataset([_sequence("a", 3)], flip_probability=1.0)[0]
    assert torch.allclose(sample["K"][0, 0, 2], torch.tensor(10 - 1 - 5.0))
    assert torch.allclose(sample["world_from_cam"][2, 0, 3], torch.tensor(-2.0))  # x translations mirrored


def test_bad_arguments():
    with pytest.raises(ValueError, match="no snippet"):
        SnippetDataset([_sequence("a", 2)], offsets=(-1, 0, 1))
    with pytest.raises(ValueError, match="distinct"):
        SnippetDataset([_sequence("a", 5)], offsets=(0, 0))
    with pytest.raises(ValueError, match="stride"):
        SnippetDataset([_sequence("a", 5)], stride=0)
    with pytest.raises(IndexError):
        SnippetDataset([_sequence("a", 5)])[99]


def test_negative_or_nan_depth_is_refused():
    sequence = _sequence("a", 3)
    depth = sequence.depth.copy()
    depth[1, 2, 2] = -1.0
    with pytest.raises(ValueError, match="negative"):
        FrameSequence(name="bad", frame_indices=[0, 1, 2], images=sequence.images, image_size=(8, 10), depth=depth)
    depth[1, 2, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        FrameSequence(name="bad", frame_indices=[0, 1, 2], images=sequence.images, image_size=(8, 10), depth=depth)
