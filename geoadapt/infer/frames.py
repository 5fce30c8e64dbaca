"""Frames of a user's recording: a folder of images or a video file, checked completely when opened.

Opening checks everything that can be checked without decoding the whole recording, so bad input fails before
any model runs: the path exists; a folder holds image files whose headers all read, with one size; a video opens
with OpenCV's reader and its first frame decodes; there are at least two frames.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Iterator, List, Optional, Tuple, Union

import numpy as np

__all__ = ["IMAGE_SUFFIXES", "FrameSource", "open_frames", "read_calibration"]

PathLike = Union[str, os.PathLike]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _natural_key(path: Path):
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


class FrameSource:
    """RGB frames in order: ``len(source)``, ``source.names`` (file stems, or 6-digit indices for a video),
    ``source.size`` ``(H, W)``, ``source.fps`` (None for a folder) and :meth:`__iter__` yielding ``[H, W, 3]``
    uint8 RGB arrays."""

    def __init__(self, path: Path, files: Optional[List[Path]], count: int, size: Tuple[int, int],
                 fps: Optional[float]) -> None:
        self.path, self.files, self.size, self.fps = path, files, size, fps
        self._count = count
        self.names = [f.stem for f in files] if files is not None else [f"{i:06d}" for i in range(count)]

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[np.ndarray]:
        import cv2

        if self.files is not None:
            for file in self.files:
                image = cv2.imread(str(file), cv2.IMREAD_COLOR)
                if image is None:
                    raise OSError(f"frame {file} could not be decoded")
                yield image[..., ::-1].copy()
            return
        capture = cv2.VideoCapture(str(self.path))
        try:
            for index in range(self._count):
                ok, image = capture.read()
                if not ok:
                    raise OSError(f"video {self.path}: frame {index} of {self._count} could not be decoded")
                yield image[..., ::-1].copy()
        finally:
            capture.release()


def _open_folder(folder: Path) -> FrameSource:
    from PIL import Image

    files = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
                   key=_natural_key)
    if not files:
        raise ValueError(f"input folder {folder} holds no image files ({', '.join(IMAGE_SUFFIXES)})")
    sizes = {}
    for file in files:
        try:
            with Image.open(file) as image:
                image.verify()
                sizes.setdefault(image.size, file)
        except Exception as error:  # PIL raises many types for broken files
            raise OSError(f"frame {file} is not a readable image ({error.__class__.__name__}: {error})") from None
    if len(sizes) > 1:
        (first, first_file), (other, other_file) = list(sizes.items())[:2]
        raise ValueError(f"frames in {folder} differ in size: {first_file.name} is {first[0]}x{first[1]}, "
                         f"{other_file.name} is {other[0]}x{other[1]} (width x height)")
    width, height = next(iter(sizes))
    return FrameSource(folder, files, len(files), (height, width), None)


def _open_video(path: Path) -> FrameSource:
    import cv2

    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise OSError(f"video {path} cannot be opened by OpenCV (unknown container or codec; convert it, e.g. "
                          "ffmpeg -i IN -c:v libx264 OUT.mp4, or extract the frames into a folder)")
        ok, first = capture.read()
        if not ok:
            raise OSError(f"video {path} opened but its first frame cannot be decoded (codec not supported?)")
        count = 1
        # CAP_PROP_FRAME_COUNT is an estimate for many containers: count by grabbing (no decoding).
        while capture.grab():
            count += 1
        fps = capture.get(cv2.CAP_PROP_FPS) or None
    finally:
        capture.release()
    return FrameSource(path, None, count, first.shape[:2], fps)


def open_frames(path: PathLike, min_frames: int = 2) -> FrameSource:
    """Open a folder of frames or a video file (module docstring for what is checked).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: an empty folder, mixed frame sizes, fewer than ``min_frames`` frames.
        OSError: an unreadable frame or a video OpenCV cannot open or decode.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"input {path} does not exist (expected a folder of frames or a video file)")
    source = _open_folder(path) if path.is_dir() else _open_video(path)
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
