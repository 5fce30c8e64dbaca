"""SimCol3D (Rau et al., the MICCAI 2022 challenge data): reader, writer and the official splits.

Layout (``root`` is the folder holding the ``SyntheticColon_*`` folders, or one of them)::

    SyntheticColon_I/
        cam.txt                                  one line: "227.60416 0 227.60416 0 237.5 237.5 0 0 1"
        SavedPosition_S1.txt                     per frame "tx ty tz" in cm (Unity, left-handed)
        SavedRotationQuaternion_S1.txt           per frame "qx qy qz qw" (scalar last)
        Frames_S1/FrameBuffer_0000.png           8-bit RGB or RGBA
        Frames_S1/Depth_0000.png                 16-bit: depth_mm = v / 65280 * 200 (the challenge's conversion)

Poses: ``P = [R(q) | t]`` is Unity's camera-to-world; ``world_from_cam = F P F`` with ``F = diag(1, -1, 1, 1)``
(as the SimCol3D evaluation does) gives right-handed OpenCV axes; translations are converted to mm.

Intrinsics: ``cam.txt``'s nine numbers have two readings in circulation. ``intrinsics="centred"`` (default, as the
reference recipe's training and evaluation loader): fx = fy = v0 and (cx, cy) = (v4, v5), i.e. 227.60416 and
(237.5, 237.5) = the centre of the 475 x 475 frames. ``intrinsics="literal"``: the row-major 3 x 3 (fx = v0,
cx = v2, fy = v4, cy = v5), as the SimCol3D visualisation script reads it.
"""

from __future__ import annotations

import os
import re
import shutil
import warnings
from pathlib import Path
from typing import Dict, List, Sequence, Tuple, Union

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from .io import DataFormatError, check_frame_files, read_float_rows, read_uint16
from .sequence import FrameSequence

__all__ = [
    "SIMCOL_DEPTH_MAX_MM",
    "SIMCOL_SPLITS",
    "UNITY_FLIP",
    "simcol_depth_to_mm",
    "mm_to_simcol_depth",
    "unity_to_opencv",
    "read_simcol_camera",
    "read_simcol_poses",
    "read_simcol",
    "write_simcol_sequence",
]

SIMCOL_DEPTH_MAX_MM = 200.0
_DEPTH_CODE = 65280.0  # 256 * 255: the value coding 200 mm (SimCol3D's evaluate_synthetic_depth.py)

_CHALLENGE_TEST = ("S5", "S10", "S15", "B5", "B10", "B15", "O1", "O2", "O3")
SIMCOL_SPLITS: Dict[str, Tuple[str, ...]] = {
    "test": _CHALLENGE_TEST,
    "test_s5_s15": ("S5", "S15"),
    "test_colon1": ("S5", "S10", "S15"),
}
"""Named test splits; ``"train"`` / ``"train_s5_s15"`` are every other sequence present, ``"all"`` all of them.
``"train_colon1"`` / ``"test_colon1"`` are the paper's experiment: SyntheticColon I only (``S*``), its three
challenge test sequences held out."""

_SPLIT_POOLS: Dict[str, str] = {"test_colon1": "S"}
"""Splits drawn from one SimCol3D part only: the sequence-name prefix of that part (SyntheticColon I: ``S``)."""

UNITY_FLIP = np.diag([1.0, -1.0, 1.0, 1.0])
"""F: the y-reflection between Unity's left-handed axes and OpenCV's right-handed ones (F = F^-1)."""

_SEQUENCE_FOLDER = re.compile(r"^Frames_([SBO]\d+)$")
_FRAME_FILE = re.compile(r"^FrameBuffer_(\d+)\.png$")


def simcol_depth_to_mm(values: np.ndarray) -> np.ndarray:
    """Depth PNG values (uint16) to mm: ``v / 65280 * 200``."""
    return values.astype(np.float32) * np.float32(SIMCOL_DEPTH_MAX_MM / _DEPTH_CODE)


def mm_to_simcol_depth(depth_mm: np.ndarray) -> np.ndarray:
    """Inverse of ``simcol_depth_to_mm``, rounded; depth beyond 200 mm saturates at 65280 as in the release."""
    codes = np.round(np.asarray(depth_mm, dtype=np.float64) * (_DEPTH_CODE / SIMCOL_DEPTH_MAX_MM))
    return np.clip(codes, 0, _DEPTH_CODE).astype(np.uint16)


def unity_to_opencv(pose: np.ndarray) -> np.ndarray:
    """``F P F``: a Unity (left-handed) camera-to-world ``[..., 4, 4]`` in right-handed OpenCV axes. Self-inverse."""
    return UNITY_FLIP @ pose @ UNITY_FLIP


def read_simcol_camera(path: Union[str, Path], intrinsics: str = "centred") -> np.ndarray:
    """``[3, 3]`` K from a ``cam.txt`` under the ``"centred"`` or ``"literal"`` reading (module docstring)."""
    path = Path(path)
    if intrinsics not in ("centred", "literal"):
        raise ValueError(f"intrinsics must be 'centred' or 'literal', got {intrinsics!r}")
    values = read_float_rows(path, 9, what="camera").reshape(-1)
    if values.size != 9:
        raise DataFormatError(f"{path}: expected one line of 9 numbers, got {values.size // 9} lines")
    if intrinsics == "literal":
        return values.reshape(3, 3)
    if not np.isclose(values[0], values[2]) or values[8] != 1.0:
        raise DataFormatError(f"{path}: the 'centred' reading expects SimCol3D's pattern 'f 0 f 0 cx cy 0 0 1', got "
                              f"{' '.join(f'{v:g}' for v in values)}; pass intrinsics='literal' for a row-major K")
    focal, cx, cy = values[0], values[4], values[5]
    return np.array([[focal, 0.0, cx], [0.0, focal, cy], [0.0, 0.0, 1.0]])


def read_simcol_poses(position_path: Union[str, Path], rotation_path: Union[str, Path]) -> np.ndarray:
    """``[N, 4, 4]`` camera-to-world in OpenCV axes and mm from the two SimCol3D pose files."""
    positions = read_float_rows(position_path, 3, what="position")
    quaternions = read_float_rows(rotation_path, 4, what="quaternion")
    if len(positions) != len(quaternions):
        raise DataFormatError(f"{position_path} has {len(positions)} poses but {rotation_path} has "
                              f"{len(quaternions)}")
    norms = np.linalg.norm(quaternions, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-3)
    if bad.size:
        raise DataFormatError(f"{rotation_path}, line {bad[0] + 1}: quaternion of norm {norms[bad[0]]:.6g}, "
                              "expected a unit quaternion 'qx qy qz qw'")
    unity = np.tile(np.eye(4), (len(positions), 1, 1))
    unity[:, :3, :3] = Rotation.from_quat(quaternions).as_matrix()
    unity[:, :3, 3] = positions * 10.0  # cm -> mm
    return unity_to_opencv(unity)


def _camera_folders(root: Path) -> List[Path]:
    if not root.is_dir():
        raise DataFormatError(f"{root}: SimCol3D root folder not found")
    if (root / "cam.txt").is_file():
        return [root]
    folders = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("SyntheticColon"))
    if not folders:
        raise DataFormatError(f"{root}: no SyntheticColon_* folders (and no cam.txt): not a SimCol3D root")
    for folder in folders:
        if not (folder / "cam.txt").is_file():
            raise DataFormatError(f"{folder / 'cam.txt'}: file not found (every SyntheticColon_* folder has one)")
    return folders


def _select(available: Sequence[str], split: Union[str, Sequence[str]]) -> List[str]:
    if isinstance(split, str):
        if split == "all":
            return list(available)
        base = split.replace("train", "test")
        if base not in SIMCOL_SPLITS:
            if split in available:  # one sequence by its name
                return [split]
            raise ValueError(f"unknown SimCol3D split {split!r}; valid: 'all', 'train', 'test', 'train_s5_s15', "
                             f"'test_s5_s15', 'train_colon1', 'test_colon1', a sequence name "
                             f"({', '.join(available)}) or a list of them")
        test = SIMCOL_SPLITS[base]
        pool = [name for name in available if re.fullmatch(rf"{_SPLIT_POOLS.get(base, '[A-Z]+')}\d+", name)]
        if split.startswith("train"):
            chosen = [name for name in pool if name not in test]
        else:
            chosen = [name for name in available if name in test]
            missing = [name for name in test if name not in available]
            if missing:
                warnings.warn(f"SimCol3D split {split!r}: sequences {missing} are not under the root; using "
                              f"{chosen}", stacklevel=3)
        if not chosen:
            raise DataFormatError(f"SimCol3D split {split!r} selects no sequence among {list(available)}")
        return chosen
    missing = [name for name in split if name not in available]
    if missing:
        raise DataFormatError(f"SimCol3D sequences {missing} not found; available: {list(available)}")
    return list(split)


def read_simcol(root: Union[str, Path], split: Union[str, Sequence[str]] = "all", *, intrinsics: str = "centred",
                validate: str = "headers") -> List[FrameSequence]:
    """Read and check SimCol3D sequences.

    Args:
        root: the folder holding ``SyntheticColon_*`` folders, or one of them.
        split: ``"all"``, ``"train"``/``"test"`` (challenge split), ``"train_s5_s15"``/``"test_s5_s15"``, or a
            list of sequence names (``["S1", "B3"]``).
        intrinsics: ``"centred"`` (default) or ``"literal"`` reading of ``cam.txt``.
        validate: ``"headers"`` checks that every file exists with the right bit depth, channels and size;
            ``"full"`` also decodes every frame and depth map.

    Returns:
        one ``FrameSequence`` per sequence (depth in mm, ``world_from_cam`` in mm, OpenCV axes).
    """
    if validate not in ("headers", "full"):
        raise ValueError(f"validate must be 'headers' or 'full', got {validate!r}")
    root = Path(root)
    found: Dict[str, Tuple[Path, Path]] = {}
    for camera_folder in _camera_folders(root):
        for folder in sorted(camera_folder.iterdir()):
            match = _SEQUENCE_FOLDER.match(folder.name)
            if match and folder.is_dir():
                if match.group(1) in found:
                    raise DataFormatError(f"{folder}: sequence {match.group(1)} also in {found[match.group(1)][1]}")
                found[match.group(1)] = (camera_folder, folder)
    if not found:
        raise DataFormatError(f"{root}: no Frames_<S|B|O><n> folders")
    names = sorted(found, key=lambda n: (n[0], int(n[1:])))
    sequences = []
    for name in _select(names, split):
        camera_folder, folder = found[name]
        sequences.append(_read_sequence(name, camera_folder, folder, intrinsics, validate))
    return sequences


def _read_sequence(name: str, camera_folder: Path, folder: Path, intrinsics: str, validate: str) -> FrameSequence:
    numbers = sorted(int(m.group(1)) for m in (_FRAME_FILE.match(p.name) for p in folder.iterdir()) if m)
    if not numbers:
        raise DataFormatError(f"{folder}: no FrameBuffer_NNNN.png frames")
    expected = range(len(numbers))
    if numbers != list(expected):
        missing = sorted(set(range(numbers[-1] + 1)) - set(numbers))
        raise DataFormatError(f"{folder / f'FrameBuffer_{missing[0]:04d}.png'}: missing frame (frames are numbered "
                              f"from 0000 without gaps; {len(missing)} missing)")
    images = [folder / f"FrameBuffer_{i:04d}.png" for i in numbers]
    depths = [folder / f"Depth_{i:04d}.png" for i in numbers]
    size = check_frame_files(images, depths, validate=validate, image_what="SimCol3D frame",
                             depth_what="SimCol3D depth")
    poses = read_simcol_poses(camera_folder / f"SavedPosition_{name}.txt",
                              camera_folder / f"SavedRotationQuaternion_{name}.txt")
    if len(poses) != len(images):
        raise DataFormatError(f"{camera_folder / f'SavedPosition_{name}.txt'}: {len(poses)} poses for {len(images)} "
                              f"frames in {folder}")
    K = read_simcol_camera(camera_folder / "cam.txt", intrinsics)
    return FrameSequence(name=name, frame_indices=np.array(numbers), images=images, image_size=size,
                         K=np.repeat(K[None], len(images), axis=0), depth=depths, depth_decoder=_decode_depth,
                         world_from_cam=poses, units="mm",
                         metadata={"camera_folder": str(camera_folder), "intrinsics": intrinsics})


def _decode_depth(path: Path) -> np.ndarray:
    return simcol_depth_to_mm(read_uint16(path, "SimCol3D depth"))


def _format(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


def _write_png(path: Path, pixels: np.ndarray, final: Path) -> None:
    """``cv2.imwrite`` that raises, naming the file's final place, instead of returning False."""
    if not cv2.imwrite(str(path), pixels):
        raise OSError(f"could not write {final} (a full disk or a folder without write permission?)")


def _replace_folder(new: Path, old: Path) -> None:
    """Put the folder ``new`` at ``old``'s place; the earlier ``old`` is moved aside first and deleted after."""
    aside = old.with_name(f".{old.name}.old.tmp")
    if aside.exists():
        shutil.rmtree(aside)
    if old.exists():
        os.replace(old, aside)
    os.replace(new, old)
    shutil.rmtree(aside, ignore_errors=True)


def write_simcol_sequence(camera_folder: Union[str, Path], name: str, images: np.ndarray, depth_mm: np.ndarray,
                          world_from_cam: np.ndarray, K: np.ndarray) -> Path:
    """Write one sequence in the SimCol3D layout (the inverse of ``read_simcol``'s conversions).

    Args:
        camera_folder: a ``SyntheticColon_*`` folder; its ``cam.txt`` is written (or must already match ``K``).
        name: ``<S|B|O><n>``, e.g. ``"S1"``.
        images: ``[N, H, W, 3]`` float RGB in [0, 1] (or uint8).
        depth_mm: ``[N, H, W]`` z-depth in mm (0 = invalid; beyond 200 mm saturates as in the release).
        world_from_cam: ``[N, 4, 4]`` camera-to-world, OpenCV axes, mm.
        K: ``[3, 3]`` with fx = fy (SimCol3D's cam.txt stores one focal length).

    Returns:
        the ``Frames_<name>`` folder.
    """
    camera_folder = Path(camera_folder)
    if not re.fullmatch(r"[SBO]\d+", name):
        raise ValueError(f"SimCol3D sequence names are <S|B|O><n> (e.g. 'S1'), got {name!r}")
    if not np.isclose(K[0, 0], K[1, 1]) or K[0, 1] != 0:
        raise ValueError(f"SimCol3D's cam.txt holds one focal length and no skew; got K = {K.tolist()}")
    camera_folder.mkdir(parents=True, exist_ok=True)
    cam_line = _format([K[0, 0], 0, K[0, 0], 0, K[0, 2], K[1, 2], 0, 0, 1]) + "\n"
    cam_path = camera_folder / "cam.txt"
    if cam_path.exists() and not np.allclose(read_simcol_camera(cam_path), K):
        raise ValueError(f"{cam_path} already holds different intrinsics; write each camera to its own folder")
    cam_path.write_text(cam_line)
    frames = camera_folder / f"Frames_{name}"
    # Written beside and swapped in whole: a sequence written again with fewer frames keeps none of the old ones.
    staging = camera_folder / f".Frames_{name}.{os.getpid()}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        for i, (image, depth) in enumerate(zip(images, depth_mm)):
            pixels = image if image.dtype == np.uint8 else np.round(np.clip(image, 0, 1) * 255).astype(np.uint8)
            _write_png(staging / f"FrameBuffer_{i:04d}.png", cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR),
                       frames / f"FrameBuffer_{i:04d}.png")
            _write_png(staging / f"Depth_{i:04d}.png", mm_to_simcol_depth(depth), frames / f"Depth_{i:04d}.png")
        _replace_folder(staging, frames)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    unity = unity_to_opencv(np.asarray(world_from_cam, dtype=np.float64))
    quaternions = Rotation.from_matrix(unity[:, :3, :3]).as_quat()
    (camera_folder / f"SavedPosition_{name}.txt").write_text(
        "".join(_format(t / 10.0) + "\n" for t in unity[:, :3, 3]))
    (camera_folder / f"SavedRotationQuaternion_{name}.txt").write_text(
        "".join(_format(q) + "\n" for q in quaternions))
    return frames
