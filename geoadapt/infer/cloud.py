"""A voxel-downsampled, coloured point cloud fused from many frames in bounded chunks."""

from __future__ import annotations

from typing import List, Tuple

import numpy as np

__all__ = ["VoxelCloud"]

class VoxelCloud:
    """Running average of the points (and colours) falling in each voxel of a regular grid.

    Memory grows with the number of occupied voxels (the output cloud), not with the points added: points are
    buffered and merged into the per-voxel sums every ``merge_every`` points.

    Args:
        voxel: the voxel edge, in the points' units (> 0).
        merge_every: points buffered before a merge.

    Example:
        >>> cloud = VoxelCloud(0.01)
        >>> cloud.add(np.zeros((5, 3)), np.full((5, 3), 200, np.uint8))
        >>> points, colours = cloud.result()
        >>> points.shape, colours[0].tolist()
        ((1, 3), [200, 200, 200])
    """

    def __init__(self, voxel: float, merge_every: int = 1 << 20) -> None:
        if not voxel > 0:
            raise ValueError(f"voxel must be > 0, got {voxel}")
        self.voxel, self.merge_every = float(voxel), merge_every
        self.keys = np.zeros((0, 3), np.int64)  # voxel indices: any extent (a long video's drift can be large)
        self.sums = np.zeros((0, 6), np.float64)   # x, y, z, r, g, b
        self.counts = np.zeros(0, np.int64)
        self.pending: List[Tuple[np.ndarray, np.ndarray]] = []
        self.pending_count = 0

    def add(self, points: np.ndarray, colours: np.ndarray) -> None:
        """Add ``points [n, 3]`` (finite) with ``colours [n, 3]`` uint8 RGB."""
        points = np.asarray(points, np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or np.shape(colours) != points.shape:
            raise ValueError(f"points and colours must both have shape [N, 3], got {list(points.shape)} and "
                             f"{list(np.shape(colours))}")
        self.pending.append((points, np.asarray(colours)))
        self.pending_count += len(points)
        if self.pending_count >= self.merge_every:
            self._merge()

    def _voxel_keys(self, points: np.ndarray) -> np.ndarray:
        return np.floor(points / self.voxel).astype(np.int64)

    def _merge(self) -> None:
        if not self.pending:
            return
        points = np.concatenate([p for p, _ in self.pending])
        colours = np.concatenate([c for _, c in self.pending]).astype(np.float64)
        self.pending, self.pending_count = [], 0
        keys = np.concatenate([self.keys, self._voxel_keys(points)])
        sums = np.concatenate([self.sums, np.concatenate([points, colours], 1)])
        counts = np.concatenate([self.counts, np.ones(len(points), np.int64)])
        self.keys, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        self.sums = np.zeros((len(self.keys), 6))
        np.add.at(self.sums, inverse, sums)
        self.counts = np.bincount(inverse, weights=counts, minlength=len(self.keys)).astype(np.int64)

    def result(self) -> Tuple[np.ndarray, np.ndarray]:
        """``(points [M, 3] float32, colours [M, 3] uint8)``: one averaged point per occupied voxel."""
        self._merge()
        mean = self.sums / np.maximum(self.counts, 1)[:, None]
        return mean[:, :3].astype(np.float32), np.clip(np.round(mean[:, 3:]), 0, 255).astype(np.uint8)
