"""Keyframe selection: frames with too little motion since the last keyframe are skipped (a still endoscope)."""

from __future__ import annotations

from typing import Optional

import numpy as np

from ..checks import check_in_range

__all__ = ["KeyframeSelector"]


class KeyframeSelector:
    """Keeps a frame when its thumbnail differs enough from the last kept one.

    Motion is the mean absolute difference of 32 x 32 grey thumbnails (intensities in [0, 1]): cheap, and it rises
    with camera motion in a textured scene. ``min_motion = 0`` keeps every frame.

    Args:
        min_motion: the smallest mean thumbnail difference of a kept frame (0.02 to 0.05 skips a still camera).
    """

    def __init__(self, min_motion: float = 0.0, size: int = 32) -> None:
        check_in_range(min_motion, "min_motion", low=0.0)
        self.min_motion, self.size = float(min_motion), size
        self.last: Optional[np.ndarray] = None

    def thumbnail(self, frame: np.ndarray) -> np.ndarray:
        """``frame [H, W, 3]`` in [0, 1] -> ``[size, size]`` grey thumbnail."""
        import cv2

        grey = np.asarray(frame, np.float32).mean(-1)
        return cv2.resize(grey, (self.size, self.size), interpolation=cv2.INTER_AREA)

    def keep(self, frame: np.ndarray) -> bool:
        """Whether ``frame`` is a keyframe (the first frame always is); a kept frame becomes the reference."""
        if self.min_motion == 0 and self.last is not None:
            return True
        thumbnail = self.thumbnail(frame)
        if self.last is not None and float(np.abs(thumbnail - self.last).mean()) < self.min_motion:
            return False
        self.last = thumbnail
        return True
