"""Writers for inference results: PLY point clouds, TUM trajectories, colour-mapped depth and trajectory plots."""

from __future__ import annotations

import json
import os
from contextlib import ExitStack
from pathlib import Path
from typing import Optional, Sequence, Tuple, Union

import numpy as np

from ..files import atomic_target, write_text_atomic

__all__ = ["PlyWriter", "write_ply", "read_ply", "write_tum", "read_tum", "write_depth_png", "write_trajectory_plot",
           "write_json_atomic"]

PathLike = Union[str, os.PathLike]


def write_json_atomic(path: PathLike, content: object) -> None:
    """Write JSON through :func:`~geoadapt.files.atomic_target`, so a reader never sees half a file."""
    write_text_atomic(path, json.dumps(content, indent=2))


class PlyWriter:
    """A binary little-endian PLY written in chunks, for clouds too large to hold at once.

    The vertex count goes into the header first, so it must be known; :meth:`close` checks that exactly that
    many points were added and only then moves the file into place.

    Example:
        >>> import numpy as np
        >>> points, colors = np.random.rand(6, 3), np.full((6, 3), 255)
        >>> with PlyWriter("cloud.ply", count=6, colors=True) as ply:
        ...     ply.add(points[:3], colors[:3]); ply.add(points[3:], colors[3:])
    """

    def __init__(self, path: PathLike, count: int, colors: bool = True) -> None:
        self.path, self.count, self.colors, self.written = Path(path), int(count), colors, 0
        header = ["ply", "format binary_little_endian 1.0", f"element vertex {self.count}",
                  "property float x", "property float y", "property float z"]
        self.fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
        if colors:
            header += ["property uchar red", "property uchar green", "property uchar blue"]
            self.fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        header.append("end_header")
        self._target = ExitStack()  # the temporary file beside path, moved over it by close()
        self.temporary = self._target.enter_context(atomic_target(self.path))
        self.handle = open(self.temporary, "wb")
        self.handle.write(("\n".join(header) + "\n").encode("ascii"))

    def add(self, points: np.ndarray, colors: Optional[np.ndarray] = None) -> None:
        """Append ``points [n, 3]`` (and ``colors [n, 3]`` uint8 RGB when the file has colours)."""
        points = np.asarray(points, dtype=np.float32)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must have shape [N, 3], got {list(points.shape)}")
        if (colors is not None) != self.colors:
            raise ValueError(f"this PLY {'has' if self.colors else 'has no'} colours: pass colors "
                             f"{'[N, 3]' if self.colors else 'None'}")
        records = np.empty(len(points), dtype=self.fields)
        records["x"], records["y"], records["z"] = points.T
        if colors is not None:
            colors = np.asarray(colors)
            if colors.shape != points.shape:
                raise ValueError(f"colors must have the shape of points {list(points.shape)}, "
                                 f"got {list(colors.shape)}")
            records["red"], records["green"], records["blue"] = np.clip(colors, 0, 255).astype(np.uint8).T
        if self.written + len(points) > self.count:
            raise ValueError(f"{self.path}: more than the {self.count} points announced in the header")
        self.handle.write(records.tobytes())
        self.written += len(points)

    def close(self) -> None:
        self.handle.close()
        if self.written != self.count:
            error = ValueError(f"{self.path}: {self.written} points written, {self.count} announced in the header")
            self._target.__exit__(ValueError, error, None)  # removes the temporary file
            raise error
        self._target.close()

    def __enter__(self) -> "PlyWriter":
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self.handle.close()
            self._target.__exit__(kind, value, traceback)


def write_ply(path: PathLike, points: np.ndarray, colors: Optional[np.ndarray] = None) -> None:
    """Write a binary little-endian PLY.

    Args:
        path: the file to write.
        points: ``[N, 3]`` float positions.
        colors: ``[N, 3]`` uint8 RGB, optional.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape [N, 3], got {list(points.shape)}")
    with PlyWriter(path, len(points), colors=colors is not None) as ply:
        ply.add(points, colors)


def read_ply(path: PathLike) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Read a PLY written by :func:`write_ply`: ``(points [N, 3] float32, colors [N, 3] uint8 or None)``."""
    with open(path, "rb") as handle:
        lines = []
        while not lines or lines[-1] != "end_header":
            line = handle.readline()
            if not line:
                raise ValueError(f"{path}: no end_header line; not a PLY file")
            lines.append(line.decode("ascii").strip())
        body = handle.read()
    if lines[0] != "ply" or "format binary_little_endian 1.0" not in lines:
        raise ValueError(f"{path}: only binary little-endian PLY files are supported")
    count = next(int(line.split()[-1]) for line in lines if line.startswith("element vertex"))
    names = [line.split()[-1] for line in lines if line.startswith("property")]
    types = {"float": "<f4", "uchar": "u1"}
    dtype = [(line.split()[-1], types[line.split()[1]]) for line in lines if line.startswith("property")]
    records = np.frombuffer(body, dtype=dtype, count=count)
    points = np.stack([records["x"], records["y"], records["z"]], axis=1)
    colors = np.stack([records["red"], records["green"], records["blue"]], axis=1) if "red" in names else None
    return points, colors


def write_tum(path: PathLike, timestamps: Sequence[float], world_from_cam: np.ndarray) -> None:
    """Write poses in TUM format: ``timestamp tx ty tz qx qy qz qw`` per line (camera-to-world)."""
    from scipy.spatial.transform import Rotation

    world_from_cam = np.asarray(world_from_cam, dtype=np.float64)
    if world_from_cam.ndim != 3 or world_from_cam.shape[1:] != (4, 4):
        raise ValueError(f"world_from_cam must have shape [N, 4, 4], got {list(world_from_cam.shape)}")
    if len(timestamps) != len(world_from_cam):
        raise ValueError(f"got {len(timestamps)} timestamps for {len(world_from_cam)} poses")
    quaternions = Rotation.from_matrix(world_from_cam[:, :3, :3]).as_quat()  # x, y, z, w
    lines = [" ".join(f"{v:.9g}" for v in (stamp, *pose[:3, 3], *quat))
             for stamp, pose, quat in zip(timestamps, world_from_cam, quaternions)]
    write_text_atomic(path, "\n".join(lines) + "\n")


def read_tum(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """Read a TUM file: ``(timestamps [N], world_from_cam [N, 4, 4])``."""
    from scipy.spatial.transform import Rotation

    rows = []
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if line.strip() and not line.startswith("#"):
            values = line.split()
            if len(values) != 8:
                raise ValueError(f"{path}:{number}: expected 8 values (timestamp tx ty tz qx qy qz qw), "
                                 f"got {len(values)}")
            rows.append([float(v) for v in values])
    data = np.asarray(rows, dtype=np.float64).reshape(-1, 8)
    poses = np.tile(np.eye(4), (len(data), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(data[:, 4:8]).as_matrix()
    poses[:, :3, 3] = data[:, 1:4]
    return data[:, 0], poses


def write_depth_png(path: PathLike, depth: np.ndarray, valid: Optional[np.ndarray] = None,
                    colormap: str = "inferno") -> None:
    """Write ``depth [H, W]`` as a colour-mapped PNG (near = bright), scaled by its 2nd-98th percentiles."""
    import cv2
    from matplotlib import colormaps

    depth = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0) if valid is None else valid & np.isfinite(depth)
    image = np.zeros(depth.shape + (3,), dtype=np.uint8)
    if valid.any():
        low, high = np.percentile(depth[valid], [2, 98])
        scaled = np.clip((high - depth) / max(high - low, 1e-12), 0, 1)
        image = (colormaps[colormap](scaled)[..., :3] * 255).astype(np.uint8)
        image[~valid] = 0
    if not cv2.imwrite(str(path), image[..., ::-1]):
        raise OSError(f"could not write {path}")


def write_trajectory_plot(path: PathLike, positions: np.ndarray, reference: Optional[np.ndarray] = None,
                          title: str = "camera trajectory") -> None:
    """Plot camera centres ``[N, 3]`` (and optionally a reference ``[N, 3]``) seen from above and from the side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(9, 4))
    for axis, (a, b, label_a, label_b) in zip(axes, [(0, 2, "x", "z"), (0, 1, "x", "y")]):
        axis.plot(positions[:, a], positions[:, b], "-o", markersize=2, label="prediction")
        if reference is not None:
            axis.plot(reference[:, a], reference[:, b], "-", color="gray", label="reference")
        axis.set_xlabel(label_a)
        axis.set_ylabel(label_b)
        axis.set_aspect("equal", adjustable="datalim")
    axes[0].legend()
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
