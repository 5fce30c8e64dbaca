"""Frames of a user's recording: a folder of images or a video file, checked completely when opened.

Reading is the data package's frame-folder / video reader (:func:`geoadapt.data.read_frames`: frames ordered by
the number in their names, every header checked for size and bit depth, videos decoded lazily with OpenCV).
Opening checks, before any model runs: the path exists; it holds exactly one recording; a video opens and its
first frame decodes; there are at least two frames; a calibration file holds a pinhole K (or is an EndoMapper
Kannala-Brandt XML, whose frames are then undistorted to a pinhole).
"""

from __future__ import annotations

import json
import os
import re
import warnings
from pathlib import Path
from typing import Iterator, Optional, Tuple, Union

import numpy as np

from ..data import FrameSequence, read_frames

__all__ = ["FrameSource", "open_frames", "read_calibration", "readable_frames"]

PathLike = Union[str, os.PathLike]


class FrameSource:
    """One recording's RGB frames in order: ``len(source)``, ``source.names`` (file stems, or 6-digit indices for
    a video), ``source.size`` ``(H, W)``, ``source.fps`` (None for a folder), ``source.K`` (the calibration at
    the frames' resolution, or None) and iteration yielding ``[H, W, 3]`` float32 RGB in [0, 1]."""

    def __init__(self, path: Path, sequence: FrameSequence, fps: Optional[float]) -> None:
        self.path, self.sequence, self.fps = path, sequence, fps
        self.size: Tuple[int, int] = tuple(sequence.image_size)
        files = sequence.images if isinstance(sequence.images, list) else None
        self.names = [Path(f).stem for f in files] if files is not None else [f"{int(i):06d}"
                                                                             for i in sequence.frame_indices]
        self.K = None if sequence.K is None else np.asarray(sequence.K[0], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.sequence)

    def __iter__(self) -> Iterator[np.ndarray]:
        for position in range(len(self.sequence)):
            yield self.sequence.load(position, with_depth=False)[0]


def readable_frames(source: FrameSource) -> Iterator[Tuple[int, str, np.ndarray]]:
    """``(position, name, frame [H, W, 3])`` for every frame that decodes at the recording's size; a frame that
    does not (a corrupt file, a failed video decode, a frame of another size) is skipped with a warning naming it,
    so one bad frame in a long recording does not end the run."""
    for position, name in enumerate(source.names):
        try:
            frame = source.sequence.load(position, with_depth=False)[0]
        except (ValueError, OSError) as error:
            warnings.warn(f"{source.path}: frame {name} (position {position}) skipped: {error}", stacklevel=2)
            continue
        yield position, name, frame


def _video_fps(path: Path) -> Optional[float]:
    import cv2

    capture = cv2.VideoCapture(str(path))
    try:
        return capture.get(cv2.CAP_PROP_FPS) or None
    finally:
        capture.release()


def open_frames(path: PathLike, min_frames: int = 2, calibration: Optional[PathLike] = None) -> FrameSource:
    """Open a folder of frames or a video file (module docstring for what is checked).

    Args:
        path: the folder or video.
        min_frames: fewest frames accepted.
        calibration: an EndoMapper ``*_geometrical.xml`` (Kannala-Brandt: frames are undistorted to a pinhole and
            ``source.K`` is that pinhole) or a pinhole file (:func:`read_calibration`).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError (``geoadapt.data.DataFormatError`` among them): no frames, several recordings, unreadable or
            mixed-size frames, a video OpenCV cannot open, fewer than ``min_frames`` frames, a bad calibration.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"input {path} does not exist (expected a folder of frames or a video file)")
    fisheye = calibration is not None and Path(calibration).suffix.lower() == ".xml"
    sequences = read_frames(path, calibration=calibration if fisheye else None, undistort=fisheye)
    if len(sequences) != 1:
        raise ValueError(f"input {path} holds {len(sequences)} recordings ({', '.join(s.name for s in sequences)}); "
                         "give one folder of frames or one video")
    source = FrameSource(path, sequences[0], _video_fps(path) if path.is_file() else None)
    if calibration is not None and not fisheye:
        source.K = read_calibration(calibration)
    if len(source) < min_frames:
        raise ValueError(f"input {path} holds {len(source)} frame(s); at least {min_frames} are needed "
                         "(pairs of frames)")
    return source


def read_calibration(path: PathLike) -> np.ndarray:
    """Pinhole ``K [3, 3]`` at the frames' own resolution from a JSON file (``{"K": [[...], ...]}`` or
    ``{"fx", "fy", "cx", "cy"}``) or a text file of 9 numbers (row-major K) or 4 (fx fy cx cy).

    Lens distortion is not modelled: undistort the frames first (or pass the calibration's pinhole part).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file {path} does not exist")
    text = path.read_text()
    try:
        content = json.loads(text)
    except json.JSONDecodeError:
        content = [float(v) for v in re.split(r"[\s,]+", text.strip()) if v]
    if isinstance(content, dict):
        if "K" in content:
            K = np.asarray(content["K"], dtype=np.float64)
        elif all(key in content for key in ("fx", "fy", "cx", "cy")):
            K = np.array([[content["fx"], 0, content["cx"]], [0, content["fy"], content["cy"]], [0, 0, 1]], float)
        else:
            raise ValueError(f"calibration {path}: expected a key 'K' or the keys fx, fy, cx, cy; got {sorted(content)}")
    elif len(content) == 9:
        K = np.asarray(content, dtype=np.float64).reshape(3, 3)
    elif len(content) == 4:
        fx, fy, cx, cy = content
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
    else:
        raise ValueError(f"calibration {path}: expected 9 numbers (K row-major) or 4 (fx fy cx cy), got {len(content)}")
    if K.shape != (3, 3) or not np.allclose(K[2], [0, 0, 1]) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"calibration {path}: not a pinhole K (positive fx, fy; last row 0 0 1): {K.tolist()}")
    return K
