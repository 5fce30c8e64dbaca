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
    geometries = [signal.PairGeometry(sample["depth"][0:1] / signal.true_distance(sample),
                                      sample["K"][0:1, 0, 0].float(), signal.true_motion(sample)[None])
                  for sample in (pairs[index] for index in range(len(pairs)))]
    table = signal.aligned_pose_table(pairs, geometries)
    # These two pairs turn by 16 degrees: alignment from the identity finds the direction and part of the angle.
    assert table["rotation_cosine"] > 0.7 and table["translation_cosine"] > 0.7
    assert table["rotation_deg_predicted"] > 0.25 * table["rotation_deg_true"]
    # From the true motion the alignment has nothing to correct: it stays close to it.
    started = signal.aligned_pose_table(pairs, geometries, from_point_maps=True)
    assert started["rotation_error_deg"] < 0.25 * table["rotation_error_deg"]
    assert started["rotation_cosine"] > 0.99


class _TrueFrames:
    """Looks a frame of ``pairs`` up by its image: its true depth, K and camera pose."""

    def __init__(self, pairs):
        self.frames = [(sample["images"][k].float(), sample["depth"][k].float(), sample["K"][k].float(),
                        sample["world_from_cam"][k].float())
                       for sample in (pairs[index] for index in range(len(pairs))) for k in range(2)]

    def find(self, image):
        return next(frame for frame in self.frames if torch.equal(frame[0], image))


class _TrueGeometry(geoadapt.GeometryBackbone):
    """Exact point maps X^(0;0), X^(1;0) of every pair (confidence 2)."""

    def __init__(self, frames):
        super().__init__()
        self.lookup = frames

    def forward(self, images):
        from geoadapt.geometry import depth_to_points, transform_points

        points = []
        for first, second in images:
            _, depth_0, K_0, world_from_0 = self.lookup.find(first)
            _, depth_1, K_1, world_from_1 = self.lookup.find(second)
            points.append(torch.cat([depth_to_points(depth_0[None], K_0[None]),
                                     transform_points((se3_inverse(world_from_0) @ world_from_1)[None],
                                                      depth_to_points(depth_1[None], K_1[None]))]))
        points = torch.stack(points)
        return geoadapt.GeometryOutput(points=points, conf=torch.full(points.shape[:-1], 2.0))


class _TrueFlow(torch.nn.Module):
    """A flow net that knows the rigid flow on the target's grid into the source."""

    def __init__(self, frames):
        super().__init__()
        self.lookup = frames

    def forward(self, source, target):
        from geoadapt.geometry import rigid_flow

        flows = []
        for source_image, target_image in zip(source, target):
            world_from_source = self.lookup.find(source_image)[3]
            _, depth, K, world_from_target = self.lookup.find(target_image)
            flows.append(rigid_flow(depth[None], K[None],
                                    (se3_inverse(world_from_source) @ world_from_target)[None])[0][0])
        return [torch.stack(flows)]


def test_flow_net_table_scores_the_true_flow_zero_and_no_flow_its_length(signal, pairs):
    class Still(torch.nn.Module):
        def forward(self, source, target):
            return [torch.zeros(source.shape[0], 2, *source.shape[-2:])]

    still = signal.flow_net_table(Still(), pairs)
    assert still["flow_net_epe_px"] == pytest.approx(still["zero_flow_epe_px"]) and still["zero_flow_epe_px"] > 1.0
    exact = signal.flow_net_table(_TrueFlow(_TrueFrames(pairs)), pairs)
    assert exact["flow_net_epe_px"] < 1e-3 and exact["zero_flow_epe_px"] == pytest.approx(still["zero_flow_epe_px"])
    assert 0.0 < exact["visible_fraction"] <= 1.0


def test_pointmap_pose_table_reads_the_true_point_maps_as_the_true_motion(signal, pairs):
    table = signal.pointmap_pose_table(pairs, signal.model_geometries(_TrueGeometry(_TrueFrames(pairs)), pairs))
    assert table["rotation_cosine"] > 0.999 and table["translation_cosine"] > 0.999
    assert table["rotation_deg_predicted"] == pytest.approx(table["rotation_deg_true"], rel=1e-3)
    assert table["rotation_error_deg"] < 1e-2
    assert table["translation_predicted"] == pytest.approx(table["translation_true"], rel=1e-3)
