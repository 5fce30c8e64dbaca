"""``geoadapt eval`` and ``geoadapt infer`` share one prediction module: for the same model and frames they give
the same per-frame depth, at the frame's resolution, with the same unseen pixels."""

import numpy as np
import pytest

import geoadapt
from geoadapt.eval import Protocol, evaluate, open_eval_dataset
from geoadapt.infer import run_inference
from geoadapt.infer.frames import open_frames
from geoadapt.registry import PROTOCOLS


@pytest.fixture
def depth_maps():
    """A protocol, registered for the test only, that keeps each frame t's depth as infer writes it."""

    @PROTOCOLS.register("depth_maps")
    class DepthMaps(Protocol):
        needs_poses = True      # as infer: both orders in one batch (one order alone differs by float rounding)

        def __init__(self):
            self.maps = {}

        def update(self, prediction, batch):
            depth, seen = batch.framing.to_source(prediction.depth[:, None].cpu().float())
            for k, frame in enumerate(batch.frame_index[:, 0].tolist()):
                self.maps[frame] = np.where(seen[k].numpy(), depth[k, 0].numpy(), np.nan).astype(np.float32)

        def result(self):
            return {"metrics": {"num_images": len(self.maps)}, "per_sequence": {}, "settings": {},
                    "maps": self.maps}

    yield
    PROTOCOLS.remove("depth_maps")


def test_eval_and_infer_give_identical_per_frame_depth(depth_maps, frame_folder, tmp_path):
    model = geoadapt.create_backbone("dust3r_tiny")
    image_size = (32, 48)                           # the 48 x 64 frames are scaled and centre-cropped
    run_inference(model, open_frames(frame_folder), tmp_path / "infer", image_size=image_size, batch_size=1,
                  progress=False)
    dataset = open_eval_dataset("frames", str(frame_folder))
    maps = evaluate(model, dataset, protocols=["depth_maps"], image_size=image_size, batch_size=1,
                    progress=False)["protocols"]["depth_maps"]["maps"]
    assert sorted(maps) == [0, 1, 2, 3, 4]          # every frame with a successor; infer also predicts frame 5
    for frame, eval_depth in maps.items():
        infer_depth = np.load(tmp_path / "infer" / "depth" / f"frame_{frame}.npy")
        assert infer_depth.shape == (48, 64) and np.isnan(infer_depth).any()     # the cropped rows are unseen
        np.testing.assert_array_equal(eval_depth, infer_depth)
