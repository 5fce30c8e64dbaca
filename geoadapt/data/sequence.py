"""``FrameSequence``: one recording's frames with whatever ground truth it has, read lazily frame by frame.

Every loader turns its files into ``FrameSequence`` objects (after checking them); ``SnippetDataset`` samples
snippets from them. Frames are kept in time order; ``frame_indices`` are the numbers in the file names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, Optional, Sequence, Tuple, Union

import numpy as np

from .io import DataFormatError, read_rgb

__all__ = ["FrameSequence", "check_depth_values"]

FrameSource = Union[Sequence[Path], np.ndarray, Callable[[int], np.ndarray]]


def check_depth_values(depth: np.ndarray, source: object) -> np.ndarray:
    """Raise DataFormatError naming ``source`` if ``depth`` holds NaN, infinite or negative values."""
    if not np.all(np.isfinite(depth)):
        raise DataFormatError(f"{source}: depth holds NaN or infinite values (use 0 for invalid pixels)")
    if np.any(depth < 0):
        raise DataFormatError(f"{source}: depth holds negative values (min {float(depth.min()):.4g}); "
                              "use 0 for invalid pixels")
    return depth


@dataclass
class FrameSequence:
    """One sequence of frames.

    Attributes:
        name: unique name within its data set (``"S1"``, ``"cecum_t1_a"``, ...).
        frame_indices: ``[N]`` the frame numbers, increasing.
        images: the frames: paths, an ``[N, H, W, 3]`` float array in [0, 1], or a function ``i -> [H, W, 3]``.
        image_size: ``(H, W)`` of every frame.
        K: ``[N, 3, 3]`` pinhole intrinsics at ``image_size`` (ground truth, calibration or an approximation; see
            the loader), or None when unknown.
        depth: per-frame depth files or an ``[N, H, W]`` array (units of the data set, 0 = invalid), or None.
        depth_decoder: turns a depth file into ``[H, W]`` float32 depth (required with depth files).
        world_from_cam: ``[N, 4, 4]`` camera-to-world (OpenCV axes, right-handed), or None.
        units: length unit of depth and translations (``"mm"``).
        remap: optional ``(image, depth or None) -> (image, depth or None)`` applied after reading (undistortion).
        metadata: anything else the loader knows (camera model, seed, parameters).
    """

    name: str
    frame_indices: np.ndarray
    images: FrameSource
    image_size: Tuple[int, int]
    K: Optional[np.ndarray] = None
    depth: Optional[Union[Sequence[Path], np.ndarray]] = None
    depth_decoder: Optional[Callable[[Path], np.ndarray]] = None
    world_from_cam: Optional[np.ndarray] = None
    units: str = "mm"
    remap: Optional[Callable[[np.ndarray, Optional[np.ndarray]], Tuple[np.ndarray, Optional[np.ndarray]]]] = None
    metadata: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frame_indices = np.asarray(self.frame_indices, dtype=np.int64)
        count = len(self.frame_indices)
        if count == 0:
            raise DataFormatError(f"sequence {self.name!r} has no frames")
        if np.any(np.diff(self.frame_indices) <= 0):
            raise DataFormatError(f"sequence {self.name!r}: frame indices must increase, got {self.frame_indices}")
        if not callable(self.images) and len(self.images) != count:
            raise DataFormatError(f"sequence {self.name!r}: {len(self.images)} images for {count} frames")
        for key, shape in (("K", (3, 3)), ("world_from_cam", (4, 4))):
            value = getattr(self, key)
            if value is not None:
                value = np.asarray(value, dtype=np.float64)
                if value.shape != (count, *shape):
                    raise DataFormatError(f"sequence {self.name!r}: {key} must have shape [{count}, {shape[0]}, "
                                          f"{shape[1]}] (one per frame), got {list(value.shape)}")
                setattr(self, key, value)
        if self.depth is not None:
            if len(self.depth) != count:
                raise DataFormatError(f"sequence {self.name!r}: {len(self.depth)} depth maps for {count} frames")
            if not isinstance(self.depth, np.ndarray) and self.depth_decoder is None:
                raise ValueError(f"sequence {self.name!r}: depth files need a depth_decoder")
            if isinstance(self.depth, np.ndarray):
                check_depth_values(self.depth, f"sequence {self.name!r}")

    def __len__(self) -> int:
        return len(self.frame_indices)

    @property
    def has_depth(self) -> bool:
        return self.depth is not None

    @property
    def has_poses(self) -> bool:
        return self.world_from_cam is not None

    def source(self, position: int) -> str:
        """A readable name of frame ``position``'s image, for error messages."""
        if isinstance(self.images, np.ndarray) or callable(self.images):
            return f"sequence {self.name!r} frame {int(self.frame_indices[position])}"
        return str(self.images[position])

    def load(self, position: int, with_depth: bool = True) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """Frame ``position`` (0-based, not the frame number): ``(image [H, W, 3] float32, depth [H, W] or None)``."""
        if isinstance(self.images, np.ndarray):
            image = np.asarray(self.images[position], dtype=np.float32)
        elif callable(self.images):
            image = np.asarray(self.images(position), dtype=np.float32)
        else:
            image = read_rgb(self.images[position])
        if image.shape[:2] != tuple(self.image_size):
            raise DataFormatError(f"{self.source(position)}: frame is {image.shape[0]}x{image.shape[1]}, expected "
                                  f"{self.image_size[0]}x{self.image_size[1]} like the rest of the sequence")
        depth = None
        if with_depth and self.depth is not None:
            if isinstance(self.depth, np.ndarray):
                depth = np.asarray(self.depth[position], dtype=np.float32)
            else:
                depth = check_depth_values(self.depth_decoder(self.depth[position]), self.depth[position])
        if self.remap is not None:
            image, depth = self.remap(image, depth)
        return image, depth
