"""C3VD (Bobrow et al. 2023, phantom colonoscopy with registered ground truth): reader.

Layout (``root`` holds one folder per sequence, e.g. ``cecum_t1_a/``, or is one)::

    cecum_t1_a/
        pose.txt                 per frame 16 comma-separated numbers: camera-to-world (mm), flattened so that
                                 reshape(4, 4) gives the transpose; the loader transposes and checks [0 0 0 1]
        0000_color.png           8-bit RGB (frame number parsed from the name; padding varies)
        0000_depth.tiff          16-bit z-depth: mm = v / 65535 * 100; v = 0 and v = 65535 are invalid
        0000_occlusion.png       8-bit, 255 where the pixel occludes other surface within 100 mm (optional)

The camera is Scaramuzza omnidirectional (``geoadapt.data.cameras.C3VD_CAMERA``). By default frames stay as
recorded and ``K`` is the pinhole approximation at the image centre (fx = fy = a0, principal point (cx, cy)),
which is *not* exact away from the centre; ``undistort=True`` resamples image and depth to an exact pinhole
(focal ``undistort_focal``, default a0) so that ``K`` holds everywhere.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Union

import numpy as np

from .cameras import C3VD_CAMERA, OmnidirectionalCamera, pinhole_matrix
from .io import DataFormatError, check_image_header, read_float_rows, read_rgb, read_uint16, select_named
from .sequence import FrameSequence

__all__ = ["C3VD_DEPTH_MAX_MM", "c3vd_depth_to_mm", "read_c3vd_poses", "read_c3vd", "read_c3vd_occlusion"]

C3VD_DEPTH_MAX_MM = 100.0
_FILES = {kind: re.compile(rf"^(\d+)_{kind}\.{ext}$") for kind, ext in
          (("color", "png"), ("depth", "tiff"), ("occlusion", "png"))}


def c3vd_depth_to_mm(values: np.ndarray) -> np.ndarray:
    """uint16 depth codes to mm (``v / 65535 * 100``); the invalid codes 0 and 65535 become 0."""
    depth = values.astype(np.float32) * np.float32(C3VD_DEPTH_MAX_MM / 65535.0)
    depth[(values == 0) | (values == 65535)] = 0.0
    return depth


def read_c3vd_poses(path: Union[str, Path]) -> np.ndarray:
    """``[N, 4, 4]`` camera-to-world (mm, OpenCV axes) from a C3VD ``pose.txt``."""
    flat = read_float_rows(path, 16, separator=",", what="pose")
    poses = flat.reshape(-1, 4, 4).transpose(0, 2, 1)
    bad = np.flatnonzero(np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > 1e-6)
    if bad.size:
        raise DataFormatError(f"{path}, line {bad[0] + 1}: after reshape(4, 4).T the last row must be [0, 0, 0, 1], "
                              f"got {poses[bad[0], 3].tolist()} (is the file in C3VD's flattened layout?)")
    return poses


def read_c3vd_occlusion(path: Union[str, Path]) -> np.ndarray:
    """``[H, W]`` bool: True where the pixel occludes other surface (C3VD ``*_occlusion.png``, 255)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint8 or image.ndim != 2:
        raise DataFormatError(f"{path}: occlusion map must be a single-channel 8-bit PNG")
    return image == 255


def _sequence_folders(root: Path) -> List[Path]:
    if not root.is_dir():
        raise DataFormatError(f"{root}: C3VD root folder not found")
    if (root / "pose.txt").is_file():
        return [root]
    folders = sorted(p for p in root.iterdir() if p.is_dir() and (p / "pose.txt").is_file())
    if not folders:
        raise DataFormatError(f"{root}: no C3VD sequence folders (each holds a pose.txt)")
    return folders


def read_c3vd(root: Union[str, Path], split: Union[str, Sequence[str]] = "all", *, undistort: bool = False,
              undistort_focal: Optional[float] = None, camera: OmnidirectionalCamera = C3VD_CAMERA,
              validate: str = "headers") -> List[FrameSequence]:
    """Read and check C3VD sequences.

    Args:
        root: a folder of sequence folders, or one sequence folder.
        split: ``"all"`` or a list of sequence names (``["cecum_t1_a"]``).
        undistort: resample frames and depth to a pinhole camera (exact ``K``).
        undistort_focal: that pinhole's focal length in pixels (default ``camera.poly[0]``).
        camera: the omnidirectional calibration (default C3VD's).
        validate: ``"headers"`` or ``"full"`` (also decode every file).

    Returns:
        one ``FrameSequence`` per sequence; depth in mm, poses in mm; ``metadata["camera"]`` is the camera model
        and ``metadata["occlusion"]`` the occlusion-map paths (or None).
    """
    if validate not in ("headers", "full"):
        raise ValueError(f"validate must be 'headers' or 'full', got {validate!r}")
    root = Path(root)
    folders = _sequence_folders(root)
    folders = select_named(folders, split, root=root, what="C3VD sequences",
                           only_all="C3VD has no named splits here; pass 'all' or a list of sequence names")
    return [_read_sequence(folder, undistort, undistort_focal, camera, validate) for folder in folders]


def _indexed(folder: Path, kind: str) -> Dict[int, Path]:
    found: Dict[int, Path] = {}
    for path in folder.iterdir():
        match = _FILES[kind].match(path.name)
        if match:
            index = int(match.group(1))
            if index in found:
                raise DataFormatError(f"{path}: frame {index} also in {found[index].name} (padding differs)")
            found[index] = path
    return found


def _read_sequence(folder: Path, undistort: bool, undistort_focal: Optional[float], camera: OmnidirectionalCamera,
                   validate: str) -> FrameSequence:
    colors, depths, occlusions = (_indexed(folder, kind) for kind in ("color", "depth", "occlusion"))
    if not colors:
        raise DataFormatError(f"{folder}: no NNNN_color.png frames")
    numbers = sorted(colors)
    gaps = sorted(set(range(numbers[-1] + 1)) - set(numbers))
    if numbers[0] != 0 or gaps:
        missing = gaps[0] if gaps else 0
        raise DataFormatError(f"{folder / f'{missing:04d}_color.png'}: missing frame (frames are numbered from 0 "
                              "without gaps)")
    for kind, files in (("depth", depths), ("occlusion", occlusions)):
        if files and sorted(files) != numbers:
            missing = sorted(set(numbers) - set(files))
            extra = sorted(set(files) - set(numbers))
            which = f"{missing[0]:04d}_{kind}" if missing else f"{extra[0]:04d}_{kind} (no colour frame)"
            raise DataFormatError(f"{folder}: {len(files)} {kind} maps for {len(numbers)} colour frames; first "
                                  f"mismatch: {which}")
    images = [colors[i] for i in numbers]
    first = check_image_header(images[0], bits=8, channels=(3, 4), what="C3VD colour frame")
    size = (first.height, first.width)
    for i in numbers:
        check_image_header(colors[i], bits=8, channels=(3, 4), what="C3VD colour frame", size=size)
        if depths:
            check_image_header(depths[i], bits=16, channels=(1,), what="C3VD depth", size=size)
        if occlusions:
            check_image_header(occlusions[i], bits=8, channels=(1,), what="C3VD occlusion map", size=size)
        if validate == "full":
            read_rgb(colors[i])
            if depths:
                read_uint16(depths[i], "C3VD depth")
    poses = read_c3vd_poses(folder / "pose.txt")
    if len(poses) != len(numbers):
        raise DataFormatError(f"{folder / 'pose.txt'}: {len(poses)} poses for {len(numbers)} frames")
    if (camera.height, camera.width) != size:
        raise DataFormatError(f"{images[0]}: frames are {size[0]}x{size[1]} but the camera model is calibrated "
                              f"for {camera.height}x{camera.width}; pass the matching camera=")
    focal = undistort_focal or camera.default_focal()
    if undistort:
        K = pinhole_matrix(focal, *size)
        remap = camera.undistorter(K, *size)
    else:
        K = np.array([[focal, 0.0, camera.cx], [0.0, focal, camera.cy], [0.0, 0.0, 1.0]])
        remap = None
    return FrameSequence(
        name=folder.name, frame_indices=np.array(numbers), images=images, image_size=size,
        K=np.repeat(K[None], len(numbers), axis=0), depth=[depths[i] for i in numbers] if depths else None,
        depth_decoder=_decode_depth, world_from_cam=poses, units="mm", remap=remap,
        metadata={"camera": camera, "undistorted": undistort,
                  "occlusion": [occlusions[i] for i in numbers] if occlusions else None})


def _decode_depth(path: Path) -> np.ndarray:
    return c3vd_depth_to_mm(read_uint16(path, "C3VD depth"))
