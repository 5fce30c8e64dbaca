"""``geoadapt.eval.baselines``: the constant-depth model and the no-motion rotation error."""

import math

import pytest
import torch

from geoadapt.eval import evaluate, open_eval_dataset
from geoadapt.eval.baselines import ConstantDepth, no_motion_rotation_error
from geoadapt.geometry import rotation_angle, se3_inverse


@pytest.fixture(scope="module")
def scenes(toy_scene):
    """Two sequences of a slanted plane seen by a moving, turning camera (tests/eval/toy_scene.py)."""
    return open_eval_dataset("toy_plane", "unused", frames=5, size=(32, 48))


def test_constant_depth_puts_every_pixel_of_every_view_at_depth_one():
    out = ConstantDepth()(torch.rand(2, 3, 3, 8, 12))
    assert out.points.shape == (2, 3, 8, 12, 3)
    assert torch.equal(out.points[..., 2], torch.ones(2, 3, 8, 12))
    assert torch.equal(out.points[..., :2], torch.zeros(2, 3, 8, 12, 2))
    assert torch.equal(out.conf, torch.ones(2, 3, 8, 12))


def test_constant_depth_runs_through_the_depth_protocol_to_a_finite_error(scenes):
    metrics = evaluate(ConstantDepth().eval(), scenes, protocols=["depth"], image_size=(32, 48),
                       progress=False)["protocols"]["depth"]["metrics"]
    assert 0.001 < metrics["abs_rel"] < 1.0  # the plane is slanted, so a constant is wrong but finite


def test_no_motion_rotation_error_is_the_rms_true_rotation_per_sequence(scenes):
    angles = {}
    for index in range(len(scenes)):
        sample = scenes[index]
        relative = se3_inverse(sample["world_from_cam"][0].double()) @ sample["world_from_cam"][1].double()
        angles.setdefault(sample["sequence"], []).append(math.degrees(float(rotation_angle(relative[:3, :3]))))
    assert len(angles) == 2 and all(len(values) == 4 for values in angles.values())
    expected = sum(math.sqrt(sum(a * a for a in values) / len(values)) for values in angles.values()) / 2
    assert no_motion_rotation_error(scenes) == pytest.approx(expected, rel=1e-6)
    assert expected > 1.0  # the scenes' cameras do turn, so the check is not 0 == 0
