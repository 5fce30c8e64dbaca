"""On-disk layout of the generic synthetic scenes (data set ``synthetic_scenes``).

::

    OUT/scene_00000/
        scene.json         {"format": "geoadapt-scene-1", "units": "mm", "depth_scale": 0.25, "seed": ...,
                            "params": {...}, "views": [{"image": "0000_color.png", "depth": "0000_depth.png",
                                                        "K": [[3 x 3]], "world_from_cam": [[4 x 4]]}, ...]}
        0000_color.png     8-bit RGB
        0000_depth.png     16-bit: depth_mm = value * depth_scale; 0 = invalid (no surface or beyond 16.38 m)

``K`` is the pinhole at the stored resolution (integer pixel grid); ``world_from_cam`` is camera-to-world in
OpenCV axes, mm. Each scene is one sequence whose frames are its views.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Sequence, Union

import cv2
import numpy as np

from .io import DataFormatError, check_frame_files, read_uint16, select_named
from .sequence import FrameSequence
from .synthetic.colon import SyntheticSequence

__all__ = ["SCENE_DEPTH_SCALE_MM", "write_scene", "read_synthetic_scenes"]

SCENE_DEPTH_SCALE_MM = 0.25
_FORMAT = "geoadapt-scene-1"


def write_scene(folder: Union[str, Path], scene: SyntheticSequence) -> Path:
    """Write one rendered scene (``render_scene``) to ``folder``; returns the ``scene.json`` path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    views = []
    for i, (image, depth) in enumerate(zip(scene.images, scene.depth)):
        color_name, depth_name = f"{i:04d}_color.png", f"{i:04d}_depth.png"
        pixels = np.round(np.clip(image, 0, 1) * 255).astype(np.uint8)
        codes = np.round(np.asarray(depth, dtype=np.float64) / SCENE_DEPTH_SCALE_MM)
        codes = np.where((codes > 65535) | ~np.isfinite(codes), 0, codes).astype(np.uint16)
        if not (cv2.imwrite(str(folder / color_name), cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR)) and
                cv2.imwrite(str(folder / depth_name), codes)):
            raise OSError(f"could not write the images of view {i} to {folder}")
        views.append({"image": color_name, "depth": depth_name, "K": scene.K[i].tolist(),
                      "world_from_cam": scene.world_from_cam[i].tolist()})
    meta = {"format": _FORMAT, "units": "mm", "depth_scale": SCENE_DEPTH_SCALE_MM, "seed": scene.seed,
            "params": scene.params, "views": views}
    path = folder / "scene.json"
    path.write_text(json.dumps(meta, indent=1) + "\n")
    return path


def _matrix(value, shape, path: Path, key: str, view: int) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise DataFormatError(f"{path}: views[{view}].{key} must be a finite {shape[0]}x{shape[1]} matrix, got "
                              f"{value!r}")
    return array


def read_synthetic_scenes(root: Union[str, Path], split: Union[str, Sequence[str]] = "all", *,
                          validate: str = "headers") -> List[FrameSequence]:
    """Read and check scenes written by ``write_scene`` (``root`` holds ``scene_*`` folders or is one).

    Args:
        split: ``"all"`` or a list of scene folder names.
        validate: ``"headers"`` (bit depths, sizes, files) or ``"full"`` (also decode every image).
    """
    if validate not in ("headers", "full"):
        raise ValueError(f"validate must be 'headers' or 'full', got {validate!r}")
    root = Path(root)
    if (root / "scene.json").is_file():
        folders = [root]
    elif root.is_dir():
        folders = sorted(p for p in root.iterdir() if (p / "scene.json").is_file())
    else:
        raise DataFormatError(f"{root}: synthetic scenes folder not found")
    if not folders:
        raise DataFormatError(f"{root}: no scene folders (each holds a scene.json)")
    folders = select_named(folders, split, root=root, what="scenes",
                           only_all="synthetic_scenes has only the split 'all' (or a list of scene names)")
    return [_read_scene(folder, validate) for folder in folders]


def _read_scene(folder: Path, validate: str) -> FrameSequence:
    path = folder / "scene.json"
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DataFormatError(f"{path}, line {error.lineno}: invalid JSON ({error.msg})") from None
    if meta.get("format") != _FORMAT or not meta.get("views"):
        raise DataFormatError(f"{path}: expected format {_FORMAT!r} with a non-empty 'views' list")
    scale = float(meta["depth_scale"])
    views = meta["views"]
    images = [folder / v["image"] for v in views]
    depths = [folder / v["depth"] for v in views]
    size = check_frame_files(images, depths, validate=validate, image_what="scene image", depth_what="scene depth")
    K = np.stack([_matrix(v["K"], (3, 3), path, "K", i) for i, v in enumerate(views)])
    poses = np.stack([_matrix(v["world_from_cam"], (4, 4), path, "world_from_cam", i) for i, v in enumerate(views)])
    bad = np.flatnonzero(np.abs(poses[:, 3] - [0, 0, 0, 1]).max(-1) > 1e-9)
    if bad.size:
        raise DataFormatError(f"{path}: views[{bad[0]}].world_from_cam's last row must be [0, 0, 0, 1]")

    def decode(depth_path: Path) -> np.ndarray:
        return read_uint16(depth_path, "scene depth").astype(np.float32) * np.float32(scale)

    return FrameSequence(name=folder.name, frame_indices=np.arange(len(views)), images=images, image_size=size,
                         K=K, depth=depths, depth_decoder=decode, world_from_cam=poses, units=meta.get("units", "mm"),
                         metadata={"seed": meta.get("seed"), "params": meta.get("params", {})})
