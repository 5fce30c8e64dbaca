"""The protocols through the whole evaluation pass: perfect on the ground truth, known errors on known faults."""

import math

import pytest
import torch

from geoadapt.eval.evaluate import dataset_frame_size, evaluate, open_eval_dataset, pair_positions
from geoadapt.predict import PairPrediction, plan_framing
from geoadapt.eval.intrinsics_protocol import IntrinsicsProtocol
from geoadapt.eval.pose_protocol import SequencePoseProtocol, sample_clip
from geoadapt.eval.protocol import PairBatch
from geoadapt.geometry import axis_angle_to_matrix, depth_to_points, se3_inverse


@pytest.fixture(scope="module")
def dataset(toy_scene):
    return open_eval_dataset("toy_plane", "unused", frames=12, size=(32, 48))


def _evaluate(model, dataset, **options):
    return evaluate(model, dataset, image_size=(32, 48), max_depth=50.0, progress=False, batch_size=4, **options)


def test_ground_truth_as_prediction_is_perfect(dataset, oracle_factory):
    results = _evaluate(oracle_factory(dataset, scale=3.0), dataset, clip_frames=6, clip_stride=1,
                        align_options={"niter": 0})["protocols"]   # the exact MST start
    depth = results["depth"]["metrics"]
    assert depth["abs_rel"] < 1e-6 and depth["rmse"] < 1e-5 and depth["a1"] == 1.0
    assert depth["scale_ratio_mean"] == pytest.approx(1 / 3, rel=1e-5) and depth["scale_ratio_std"] < 1e-6
    assert depth["num_images"] == 2 * 11 and set(results["depth"]["per_sequence"]) == {"plane0", "plane1"}
    pointmap = results["pointmap"]["metrics"]
    assert pointmap["accuracy"] < 1e-4 and pointmap["completeness"] < 1e-4
    assert results["intrinsics"]["metrics"]["focal_abs_rel"] < 1e-4
    pose = results["pose"]["metrics"]
    assert pose["ate"] < 1e-5 and pose["rpe_trans"] < 1e-5 and pose["rpe_rot_deg"] < 1e-3
    assert pose["ate_sfm5"] < 1e-5 and pose["simcol_ate"] < 1e-5 and pose["num_sequences"] == 2
    clips = results["pose"]["clips"]
    assert clips["metrics"]["chain"]["ate"] < 1e-5
    assert clips["metrics"]["global"]["ate"] < 1e-4 and clips["metrics"]["global"]["rpe_rot_deg"] < 1e-3
    assert all(len(clip) == 6 for clip in clips["settings"]["clips"].values())
    assert clips["settings"]["seeds"] == {"plane0": 0, "plane1": 1}


def test_pnp_pair_poses_of_the_ground_truth(dataset, oracle_factory):
    results = _evaluate(oracle_factory(dataset), dataset, protocols=["pose"], pose_method="pnp", clip_frames=0)
    pose = results["protocols"]["pose"]["metrics"]
    assert pose["ate"] < 1e-3 and pose["rpe_rot_deg"] < 0.05 and "clips" not in results["protocols"]["pose"]


def test_the_models_own_poses_pair_by_pair_and_for_a_whole_clip(dataset, oracle_factory):
    """pose_method='model' (no fitting) and the clip method 'multiview' (one pass per clip, no chaining)."""
    results = _evaluate(oracle_factory(dataset, scale=2.0), dataset, protocols=["pose"], pose_method="model",
                        clip_frames=5, clip_methods=["chain", "multiview"])["protocols"]["pose"]
    assert results["metrics"]["ate"] < 1e-5 and results["metrics"]["rpe_rot_deg"] < 1e-3
    multiview = results["clips"]["metrics"]["multiview"]
    assert multiview["ate"] < 1e-5 and multiview["rpe_rot_deg"] < 1e-3 and multiview["num_sequences"] == 2


def test_multiview_clips_need_a_model_with_poses(toy_scene):
    import geoadapt
    from geoadapt.predict import multiview_trajectory

    with pytest.raises(ValueError, match="clip method 'multiview' runs the model on all 3 frames.*exactly 2 views"):
        multiview_trajectory(geoadapt.create_backbone("dust3r_tiny"), torch.rand(3, 3, 32, 48))
    with pytest.raises(ValueError, match="clip method 'multiview' needs a backbone that predicts poses"):
        multiview_trajectory(geoadapt.create_backbone("dust3r_tiny"), torch.rand(2, 3, 32, 48))
    trajectory = multiview_trajectory(geoadapt.create_backbone("pi3_tiny"), torch.rand(4, 3, 28, 42))
    assert trajectory.shape == (4, 4, 4)
    torch.testing.assert_close(trajectory[0], torch.eye(4, dtype=torch.float64), atol=1e-5, rtol=0)


def _pair_batch(sample_batch, framing):
    return PairBatch(sequence=list(sample_batch["sequence"]), frame_index=sample_batch["frame_index"],
                     framing=framing, depth=sample_batch["depth"][:, 0], K=sample_batch["K"][:, 0],
                     world_from_cam=sample_batch["world_from_cam"])


def _truth(sample_batch):
    depth, K, poses = (sample_batch[k].double() for k in ("depth", "K", "world_from_cam"))
    points = depth_to_points(depth[:, 0], K[:, 0])
    cam1_from_cam0 = se3_inverse(poses[:, 1]) @ poses[:, 0]
    return PairPrediction(points=points, depth=points[..., 2], conf=torch.ones(points.shape[:-1]),
                          focal=K[:, 0, 0, 0], cam1_from_cam0=cam1_from_cam0, next_depth=depth[:, 1])


def test_known_focal_error(dataset):
    batch = torch.utils.data.default_collate([dataset[i] for i in range(4)])
    framing = plan_framing((32, 48), (64, 96))       # the focal doubles with the resize: compared at the input
    protocol = IntrinsicsProtocol()
    truth = _truth(batch)
    truth.focal = 2 * 1.2 * truth.focal
    protocol.update(truth, _pair_batch(batch, framing))
    assert protocol.result()["metrics"]["focal_rel"] == pytest.approx(0.2, rel=1e-9)


def test_known_rotation_error_of_every_pair(dataset):
    """A 1 degree error in every relative rotation is a 1 degree RPE-rot, whatever the Sim(3) alignment."""
    batch = torch.utils.data.default_collate([dataset[i] for i in range(11)])
    truth = _truth(batch)
    error = torch.eye(4, dtype=torch.float64)
    error[:3, :3] = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.radians(1.0)], dtype=torch.float64))
    truth.cam1_from_cam0 = error @ truth.cam1_from_cam0
    protocol = SequencePoseProtocol()
    protocol.update(truth, _pair_batch(batch, plan_framing((32, 48), (32, 48))))
    assert protocol.result()["metrics"]["rpe_rot_deg"] == pytest.approx(1.0, rel=1e-6)


def test_clip_sampling_is_seeded():
    frames = list(range(100))
    assert sample_clip(frames, 10, 2, seed=3) == sample_clip(frames, 10, 2, seed=3)
    clip = sample_clip(frames, 10, 2, seed=3)
    assert len(clip) == 10 and all(b - a == 2 for a, b in zip(clip, clip[1:]))
    assert sample_clip(list(range(5)), 10, 1, seed=0) == list(range(5))


def test_missing_ground_truth_is_reported_before_any_work(toy_scene, oracle_factory):
    class NoDepth(torch.utils.data.Dataset):
        def __init__(self, inner):
            self.inner = inner

        def __len__(self):
            return len(self.inner)

        def __getitem__(self, item):
            sample = dict(self.inner[item])
            del sample["depth"]
            return sample

    inner = open_eval_dataset("toy_plane", "unused", frames=4)
    with pytest.raises(ValueError, match="protocol 'depth' needs ground-truth depth"):
        evaluate(torch.nn.Linear(1, 1), NoDepth(inner), protocols=["depth"], image_size=(64, 64), progress=False)
    with pytest.raises(ValueError, match="offset 0"):
        pair_positions([-1, 1])


def test_dataset_frame_size_from_the_sequences_or_the_first_sample(dataset):
    import numpy as np

    from geoadapt.data.sequence import FrameSequence
    from geoadapt.data.snippets import SnippetDataset

    def sequence(name, height, width):
        return FrameSequence(name=name, frame_indices=np.arange(2), image_size=(height, width),
                             images=np.zeros((2, height, width, 3), np.float32))

    assert dataset_frame_size(dataset) == (32, 48)     # toy_plane: not a SnippetDataset, its first sample
    assert dataset_frame_size(SnippetDataset([sequence("a", 30, 40), sequence("b", 30, 40)], offsets=(0, 1))) == (30, 40)
    with pytest.raises(ValueError, match="frames of different sizes .*a: 30x40, b: 40x40"):
        dataset_frame_size(SnippetDataset([sequence("a", 30, 40), sequence("b", 40, 40)], offsets=(0, 1)))
