"""KeyframeSelector: a still camera's frames are skipped, moving ones kept."""

import numpy as np
import pytest

from geoadapt.infer.keyframes import KeyframeSelector


def _frame(shift):
    x = np.arange(64, dtype=np.float32)
    image = 0.5 + 0.4 * np.sin((x[None, :] + shift) / 3.0) * np.cos(x[:, None] / 5.0)
    return np.repeat(image[..., None], 3, axis=-1)


def test_still_frames_are_skipped_and_motion_is_measured_from_the_last_keyframe():
    selector = KeyframeSelector(min_motion=0.02)
    kept = [selector.keep(_frame(shift)) for shift in (0, 0, 0.1, 0.2, 8, 8, 16)]
    # 0.1 and 0.2 stay close to the keyframe at 0; 8 is far from it; the second 8 repeats it; 16 is far again.
    assert kept == [True, False, False, False, True, False, True]


def test_zero_keeps_every_frame():
    selector = KeyframeSelector(0.0)
    assert all(selector.keep(_frame(0)) for _ in range(3))


def test_negative_threshold():
    with pytest.raises(ValueError, match="min_motion"):
        KeyframeSelector(-0.1)
