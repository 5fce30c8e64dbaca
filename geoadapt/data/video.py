"""Frames without ground truth: a folder of images, a folder of such folders, or video files (EndoMapper, own data).

Frames are ordered by the last number in their file name (``out12.png``, ``frame_000012.jpg``), or by name when
names carry no number. Video files (``.mov``, ``.mp4``, ``.avi``, ``.mkv``) are decoded lazily with OpenCV.

Calibration (optional): an EndoMapper ``Endoscope_NN_geometrical.xml`` (calibu ``kb4`` = Kannala-Brandt) gives
``K`` (the fisheye's pinhole part) and, with ``undistort=True``, exact pinhole frames.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path
from typing import List, Optional, Sequence, Union

import cv2
import numpy as np

from .cameras import KannalaBrandtCamera, pinhole_matrix
from .io import DataFormatError, read_image_header, select_named
from .sequence import FrameSequence

__all__ = ["read_endomapper_calibration", "read_frames", "VideoFrames"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mov", ".mp4", ".avi", ".mkv")
_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def read_endomapper_calibration(path: Union[str, Path]) -> KannalaBrandtCamera:
    """A Kannala-Brandt camera from an EndoMapper ``*_geometrical.xml`` (``<params>[fx; fy; cx; cy; k1..k4]``)."""
    path = Path(path)
    try:
        tree = ElementTree.parse(path)
    except (ElementTree.ParseError, OSError) as error:
        raise DataFormatError(f"{path}: unreadable calibration XML ({error})") from None
    model = next((el for el in tree.iter() if el.tag.endswith("camera_model")), None)
    if model is not None and "kb4" not in model.get("type", "kb4"):
        raise DataFormatError(f"{path}: camera model {model.get('type')!r} is not Kannala-Brandt (calibu ..._kb4)")
    fields = {el.tag: (el.text or "") for el in tree.iter() if el.tag in ("params", "width", "height")}
    if "params" not in fields:
        raise DataFormatError(f"{path}: no <params> element")
    values = [float(v) for v in re.findall(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?", fields["params"])]
    if len(values) != 8:
        raise DataFormatError(f"{path}: <params> must hold 8 numbers [fx; fy; cx; cy; k1; k2; k3; k4], got {values}")
    try:
        width, height = int(fields["width"]), int(fields["height"])
    except (KeyError, ValueError):
        raise DataFormatError(f"{path}: <width> and <height> must be integers") from None
    fx, fy, cx, cy, *k = values
    return KannalaBrandtCamera(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy, k=tuple(k))


class VideoFrames:
    """Random access to the frames of a video file: ``frames[i] -> [H, W, 3]`` float32 RGB in [0, 1]."""

    def __init__(self, path: Union[str, Path]) -> None:
        self.path = Path(path)
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            raise DataFormatError(f"{self.path}: OpenCV cannot open this video")
        self.count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        ok, frame = capture.read()
        capture.release()
        if not ok or self.count <= 0:
            raise DataFormatError(f"{self.path}: video has no decodable frame")
        self.size = frame.shape[:2]
        self._capture: Optional[cv2.VideoCapture] = None
        self._next = 0

    def __len__(self) -> int:
        return self.count

    def __call__(self, index: int) -> np.ndarray:
        if self._capture is None:  # opened lazily, so each DataLoader worker gets its own decoder
            self._capture = cv2.VideoCapture(str(self.path))
            self._next = 0
        if index != self._next:
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, frame = self._capture.read()
        if not ok:
            raise DataFormatError(f"{self.path}: cannot decode frame {index} of {self.count}")
        self._next = index + 1
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_capture"] = None
        return state


def _image_sequence(folder: Path, name: str) -> Optional[FrameSequence]:
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    if not files:
        return None
    numbered = [(_LAST_NUMBER.search(p.stem), p) for p in files]
    if all(match for match, _ in numbered):
        ordered = sorted((int(match.group(1)), p) for match, p in numbered)
        indices = [i for i, _ in ordered]
        if len(set(indices)) != len(indices):
            duplicate = next(i for i in indices if indices.count(i) > 1)
            raise DataFormatError(f"{folder}: two frames carry the number {duplicate}")
        files = [p for _, p in ordered]
    else:
        files = sorted(files)
        indices = list(range(len(files)))
    first = read_image_header(files[0])
    size = (first.height, first.width)
    for path in files:
        header = read_image_header(path)
        if (header.height, header.width) != size:
            raise DataFormatError(f"{path}: frame is {header.height}x{header.width}, expected {size[0]}x{size[1]} "
                                  "like the first frame")
        if header.bits not in (8, 16) or header.channels not in (1, 3, 4):
            raise DataFormatError(f"{path}: frames must be 8- or 16-bit grey, RGB or RGBA, got {header.bits}-bit "
                                  f"with {header.channels} channel(s)")
    return FrameSequence(name=name, frame_indices=np.array(indices), images=files, image_size=size,
                         metadata={"source": str(folder)})


def _video_sequence(path: Path) -> FrameSequence:
    frames = VideoFrames(path)
    return FrameSequence(name=path.stem, frame_indices=np.arange(len(frames)), images=frames,
                         image_size=tuple(frames.size), metadata={"source": str(path)})


def read_frames(root: Union[str, Path], split: Union[str, Sequence[str]] = "all", *,
                calibration: Union[None, str, Path, KannalaBrandtCamera] = None, undistort: bool = False,
                undistort_focal: Optional[float] = None, validate: str = "headers") -> List[FrameSequence]:
    """Read frame folders or videos as sequences without ground truth.

    Args:
        root: a video file, a folder of frames, or a folder of frame folders and/or videos (EndoMapper
            ``Sequences/Seq_NNN/Seq_NNN.mov`` too: videos one level down are found).
        split: ``"all"`` or a list of sequence names (folder names or video file stems).
        calibration: a Kannala-Brandt camera or the path of an EndoMapper ``*_geometrical.xml``.
        undistort: resample frames to a pinhole (needs ``calibration``); focal ``undistort_focal`` (default
            the calibration's mean focal length), principal point at the image centre.
        validate: ``"headers"`` (every frame's header: size, bit depth) or ``"full"`` (decode every frame).

    Returns:
        sequences with ``K`` from the calibration (or None: samples then carry the conventional guess focal =
        longer side) and no depth or poses.
    """
    if validate not in ("headers", "full"):
        raise ValueError(f"validate must be 'headers' or 'full', got {validate!r}")
    if undistort and calibration is None:
        raise ValueError("undistort=True needs a calibration (an EndoMapper *_geometrical.xml or a camera)")
    root = Path(root)
    if not root.exists():
        raise DataFormatError(f"{root}: no such video or frame folder")
    if root.is_file():
        if root.suffix.lower() not in VIDEO_SUFFIXES:
            raise DataFormatError(f"{root}: not a video ({', '.join(VIDEO_SUFFIXES)}) or a folder of frames")
        sequences = [_video_sequence(root)]
    else:
        single = _image_sequence(root, root.name)
        sequences = [single] if single else []
        for child in sorted(root.iterdir()):
            if child.is_file() and child.suffix.lower() in VIDEO_SUFFIXES:
                sequences.append(_video_sequence(child))
            elif child.is_dir():
                sub = _image_sequence(child, child.name)
                if sub:
                    sequences.append(sub)
                sequences.extend(_video_sequence(v) for v in sorted(child.iterdir())
                                 if v.is_file() and v.suffix.lower() in VIDEO_SUFFIXES)
    if not sequences:
        raise DataFormatError(f"{root}: no frames ({', '.join(IMAGE_SUFFIXES)}) or videos found")
    sequences = select_named(sequences, split, root=root, what="sequences",
                             only_all="frame folders have only the split 'all' (or a list of sequence names)")
    if validate == "full":
        for sequence in sequences:
            for position in range(len(sequence)):
                sequence.load(position, with_depth=False)
    if isinstance(calibration, (str, Path)):
        calibration = read_endomapper_calibration(calibration)
    if calibration is not None:
        sequences = [_calibrated(s, calibration, undistort, undistort_focal) for s in sequences]
    return sequences


def _calibrated(sequence: FrameSequence, camera: KannalaBrandtCamera, undistort: bool,
                undistort_focal: Optional[float]) -> FrameSequence:
    if (camera.height, camera.width) != tuple(sequence.image_size):
        raise DataFormatError(f"{sequence.source(0)}: frames are {sequence.image_size[0]}x{sequence.image_size[1]} "
                              f"but the calibration is for {camera.height}x{camera.width}")
    if undistort:
        K = pinhole_matrix(undistort_focal or camera.default_focal(), *sequence.image_size)
        sequence.remap = camera.undistorter(K, *sequence.image_size)
    else:
        K = camera.matrix
    sequence.K = np.repeat(K[None], len(sequence), axis=0)
    sequence.metadata.update(camera=camera, undistorted=undistort)
    return sequence
