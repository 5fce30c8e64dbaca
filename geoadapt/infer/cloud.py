"""A voxel-downsampled, coloured point cloud fused from many frames in bounded memory.

A long video's cloud (a 10,000-frame colon video: about 10 million occupied voxels) does not fit the bound the
rest of the reconstruction keeps, so points go to disk as they arrive, split by a hash of their voxel into
partitions; each partition is then averaged on its own (every voxel lies in exactly one) and streamed into the PLY.
Memory is one partition and one buffer, whatever the length of the video.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Iterator, List, Optional, Tuple, Union

import numpy as np

from .writers import PlyWriter

__all__ = ["VoxelCloud"]

_RECORD = np.dtype([("xyz", "<f8", 3), ("rgb", "u1", 3)])
_HASH = np.array([73856093, 19349663, 83492791], np.uint64)  # the spatial hash of Teschner et al. (2003)


class VoxelCloud:
    """Average of the points (and colours) falling in each voxel of a regular grid, spilled to disk.

    Args:
        voxel: the voxel edge, in the points' units (> 0).
        folder: where the partitions are written (a temporary folder inside it, removed by :meth:`close`); default
            the system's temporary folder.
        partitions: how many parts the voxels are hashed into (memory at the end is about 1 / ``partitions`` of
            the points).
        buffer_points: points held before they are written to the partitions.

    Example:
        >>> cloud = VoxelCloud(0.01)
        >>> cloud.add(np.zeros((5, 3)), np.full((5, 3), 200, np.uint8))
        >>> points, colours = cloud.result()
        >>> points.shape, colours[0].tolist()
        ((1, 3), [200, 200, 200])
    """

    def __init__(self, voxel: float, folder: Optional[Union[str, Path]] = None, partitions: int = 64,
                 buffer_points: int = 1 << 18) -> None:
        if not voxel > 0:
            raise ValueError(f"voxel must be > 0, got {voxel}")
        if partitions < 1:
            raise ValueError(f"partitions must be >= 1, got {partitions}")
        self.voxel, self.partitions, self.buffer_points = float(voxel), int(partitions), int(buffer_points)
        self._folder = tempfile.TemporaryDirectory(prefix="voxel_cloud_", dir=folder)
        self.pending: List[np.ndarray] = []
        self.pending_count = 0
        self.spilled = 0

    def _part(self, number: int) -> Path:
        return Path(self._folder.name) / f"{number:04d}.bin"

    def add(self, points: np.ndarray, colours: np.ndarray) -> None:
        """Add ``points [n, 3]`` (finite) with ``colours [n, 3]`` uint8 RGB."""
        points = np.asarray(points, np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or np.shape(colours) != points.shape:
            raise ValueError(f"points and colours must both have shape [N, 3], got {list(points.shape)} and "
                             f"{list(np.shape(colours))}")
        records = np.empty(len(points), _RECORD)
        records["xyz"], records["rgb"] = points, colours
        self.pending.append(records)
        self.pending_count += len(records)
        if self.pending_count >= self.buffer_points:
            self._spill()

    def _voxel_keys(self, xyz: np.ndarray) -> np.ndarray:
        return np.floor(xyz / self.voxel).astype(np.int64)  # any extent: a long video's drift can be large

    def _spill(self) -> None:
        if not self.pending:
            return
        records = np.concatenate(self.pending)
        self.pending, self.pending_count = [], 0
        hashed = np.bitwise_xor.reduce(self._voxel_keys(records["xyz"]).view(np.uint64) * _HASH, axis=1)
        part = (hashed % np.uint64(self.partitions)).astype(np.int64)
        order = np.argsort(part, kind="stable")
        bounds = np.searchsorted(part[order], np.arange(self.partitions + 1))
        for number in range(self.partitions):
            if bounds[number + 1] > bounds[number]:
                with open(self._part(number), "ab") as handle:
                    records[order[bounds[number]:bounds[number + 1]]].tofile(handle)
        self.spilled += len(records)

    def parts(self) -> Iterator[Tuple[np.ndarray, np.ndarray]]:
        """``(points [m, 3] float32, colours [m, 3] uint8)`` per partition: one averaged point per voxel."""
        self._spill()
        for number in range(self.partitions):
            if not self._part(number).is_file():
                continue
            records = np.fromfile(self._part(number), _RECORD)
            _, inverse, counts = np.unique(self._voxel_keys(records["xyz"]), axis=0, return_inverse=True,
                                           return_counts=True)
            inverse = inverse.reshape(-1)
            values = np.concatenate([records["xyz"], records["rgb"].astype(np.float64)], axis=1)
            mean = np.stack([np.bincount(inverse, weights=column, minlength=len(counts)) for column in values.T],
                            axis=1) / counts[:, None]
            yield mean[:, :3].astype(np.float32), np.clip(np.round(mean[:, 3:]), 0, 255).astype(np.uint8)

    def result(self) -> Tuple[np.ndarray, np.ndarray]:
        """Every partition at once, ``(points [M, 3] float32, colours [M, 3] uint8)`` (small clouds)."""
        parts = list(self.parts()) or [(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8))]
        return np.concatenate([p for p, _ in parts]), np.concatenate([c for _, c in parts])

    def write_ply(self, path: Union[str, Path]) -> int:
        """Write the cloud as a coloured binary PLY, one partition at a time; returns the number of points."""
        reduced = Path(self._folder.name) / "reduced"
        reduced.mkdir(exist_ok=True)
        files, count = [], 0  # the PLY header needs the count first: each averaged partition waits on disk
        for number, (points, colours) in enumerate(self.parts()):
            files.append((reduced / f"{number:04d}_points.npy", reduced / f"{number:04d}_colours.npy"))
            np.save(files[-1][0], points)
            np.save(files[-1][1], colours)
            count += len(points)
        with PlyWriter(path, count, colors=True) as ply:
            for points_file, colours_file in files:
                ply.add(np.load(points_file), np.load(colours_file))
        return count

    def close(self) -> None:
        """Remove the partitions from disk."""
        self._folder.cleanup()

    def __enter__(self) -> "VoxelCloud":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
