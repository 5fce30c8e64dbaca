"""``benchmarks/self_supervision_signal.py`` on a few rendered colon frames, with the bundled model."""

import numpy as np
import pytest
import torch

import geoadapt
from geoadapt.data import FrameSequence, SnippetDataset
from geoadapt.data.synthetic import render_colon_sequence
from geoadapt.geometry import se3_inverse


@pytest.fixture(scope="module")
def signal(load_benchmark):
    return load_benchmark("self_supervision_signal")


@pytest.fixture(scope="module")
def pairs():
    rendered = render_colon_sequence(7, 3, 128, 128)
    sequence = FrameSequence(name="S1", frame_indices=np.arange(3), images=rendered.images, image_size=(128, 128),
                             K=rendered.K, depth=rendered.depth, world_from_cam=rendered.world_from_cam)
    return SnippetDataset([sequence], offsets=(0, 1), size=(128, 128))


def test_true_motion_is_next_from_current_in_units_of_the_mean_point_distance(signal, pairs):
    sample = pairs[0]
    motion = signal.true_motion(sample)
    expected = se3_inverse(sample["world_from_cam"][1]) @ sample["world_from_cam"][0]
    assert torch.allclose(motion[:3, :3], expected[:3, :3])
    assert torch.allclose(motion[:3, 3] * signal.true_distance(sample), expected[:3, 3], rtol=1e-5, atol=1e-6)


def test_the_true_geometry_explains_the_frames_and_no_motion_does_not(signal, pairs):
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()
    geometries = signal.model_geometries(model, pairs)
    assert len(geometries) == len(pairs)
    table = signal.photometric_table(pairs, geometries)
    assert len(table) == 8
    assert table["true depth, true K, true pose"] < 0.5 * table["true depth, true K, identity pose"]
    # Without motion the reconstruction is the source itself, whatever the depth and intrinsics.
    identity = [value for name, value in table.items() if name.endswith("identity pose")]
    assert max(identity) - min(identity) < 1e-5
    focals = signal.focal_table(pairs, geometries)
    assert list(focals) == ["S1"] and focals["S1"]["true"] == pytest.approx(float(pairs[0]["K"][0, 0, 0]))
    assert focals["S1"]["model"] > 0


def test_pose_net_table_reads_an_identity_pose_net_as_no_motion(signal, pairs):
    class Identity(torch.nn.Module):
        def forward(self, first, second):
            return torch.eye(4).expand(first.shape[0], 4, 4)

    table = signal.pose_net_table(Identity(), pairs)
    assert table["rotation_deg_predicted"] == 0.0 and table["translation_predicted"] == 0.0
    assert table["rotation_deg_true"] > 0 and table["translation_true"] > 0


def test_alignment_with_the_true_geometry_finds_the_true_motion(signal, pairs):
    geometries = [(sample["depth"][0:1] / signal.true_distance(sample), sample["K"][0:1, 0, 0].float())
                  for sample in (pairs[index] for index in range(len(pairs)))]
    table = signal.aligned_pose_table(pairs, geometries)
    # These two pairs turn by 16 degrees: alignment from the identity finds the direction and part of the angle.
    assert table["rotation_cosine"] > 0.7 and table["translation_cosine"] > 0.7
    assert table["rotation_deg_predicted"] > 0.25 * table["rotation_deg_true"]
