"""Framing: uniform scale plus centre crop or pad; K follows; predictions return to the frame's grid."""

import pytest
import torch

from geoadapt.predict.framing import fit_images, plan_framing
from geoadapt.geometry import project


@pytest.mark.parametrize("mode", ["crop", "pad"])
def test_intrinsics_follow_the_pixels(mode):
    """A point projects, in the fitted image, to where its source pixel went (target = scale * source + offset)."""
    framing = plan_framing((48, 80), (64, 64), mode)
    K = torch.tensor([[[60.0, 0, 40.5], [0, 62.0, 23.0], [0, 0, 1]]])
    points = torch.tensor([[[0.3, -0.2, 2.0], [-0.5, 0.1, 3.0]]])
    source_uv, _ = project(points, K)
    target_uv, _ = project(points, framing.adjust_intrinsics(K))
    # Pixel centres at integers: centre of source pixel i lands at (i + 0.5) * scale - 0.5 + offset.
    expected = (source_uv + 0.5) * framing.scale - 0.5 + torch.tensor(framing.offset)
    torch.testing.assert_close(target_uv, expected)
    torch.testing.assert_close(framing.intrinsics_to_source(framing.adjust_intrinsics(K)), K)


def test_crop_and_pad_keep_the_aspect_ratio():
    images = torch.rand(2, 3, 48, 80)
    cropped, crop = fit_images(images, (64, 64), "crop")
    padded, pad = fit_images(images, (64, 64), "pad")
    assert cropped.shape == padded.shape == (2, 3, 64, 64)
    assert crop.scale == pytest.approx(64 / 48) and pad.scale == pytest.approx(64 / 80)
    assert crop.scaled_size == (64, 107) and pad.scaled_size == (38, 64)
    mask = pad.input_mask()
    assert int(mask.sum()) == 38 * 64 and bool((padded[:, :, ~mask] == 0).all())


@pytest.mark.parametrize("mode", ["crop", "pad"])
def test_maps_return_to_the_source_grid(mode):
    framing = plan_framing((48, 80), (64, 64), mode)
    ramp = torch.arange(80, dtype=torch.float32).expand(1, 1, 48, 80)       # value = source column
    fitted, _ = fit_images(ramp.expand(1, 3, 48, 80) / 80, (64, 64), mode)
    back, valid = framing.to_source(fitted[:, :1] * 80)
    assert back.shape == (1, 1, 48, 80) and valid.shape == (1, 48, 80)
    if mode == "crop":
        assert not valid[0, :, 0].any() and valid[0, :, 40].all()          # the cut-off sides are invalid
    else:
        assert valid.all()
    inner = valid[0] & (ramp[0, 0] > 12) & (ramp[0, 0] < 68)
    torch.testing.assert_close(back[0, 0][inner], ramp[0, 0][inner], atol=1.0, rtol=0)


def test_bad_mode_and_size():
    with pytest.raises(ValueError, match="mode must be one of"):
        plan_framing((4, 4), (8, 8), "squash")
    with pytest.raises(ValueError, match="must be positive"):
        plan_framing((0, 4), (8, 8))
