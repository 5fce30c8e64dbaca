"""A stand-in data set for the evaluation and inference tests: a textured slanted plane seen by a moving camera.

Exact ground truth in closed form (ray-plane intersection): z-depth, K, world_from_cam. Registered as the data set
``toy_plane`` (``open(root, split=None, offsets=(0, 1), sequences=2, frames=8, size=(64, 64))``; ``root`` is
ignored) with a depth cap of 50.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Sequence, Tuple

import numpy as np
import torch
from torch.utils.data import Dataset

from geoadapt.geometry import axis_angle_to_matrix
from geoadapt.registry import DATASETS

PLANE_Z, PLANE_SLOPE = 10.0, 0.2   # the plane z - slope * x = PLANE_Z (world frame)


@contextlib.contextmanager
def one_thread():
    """Tiny models run faster on one thread than fighting over the machine's two cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def write_frames(folder, count: int, size: Tuple[int, int] = (48, 64), sequence: int = 0):
    """Render ``count`` frames of a sequence as PNG files ``frame_0.png ...`` into ``folder``; returns the paths."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    K = toy_intrinsics(*size)
    paths = []
    for t in range(count):
        image, _ = render(toy_pose(sequence, t), K, *size)
        paths.append(folder / f"frame_{t}.png")
        cv2.imwrite(str(paths[-1]), (image.permute(1, 2, 0).numpy()[..., ::-1] * 255).round().astype(np.uint8))
    return paths


def write_synthetic_colon(root, sequences: int = 2, frames: int = 8, size: int = 64):
    """Render ``sequences`` synthetic colon sequences (the data package's renderer) in the SimCol3D layout under
    ``root``, each camera in its own ``SyntheticColon_*`` folder; returns the rendered sequences."""
    from geoadapt.data import write_simcol_sequence
    from geoadapt.data.synthetic.colon import render_colon_sequence

    rendered = []
    for index in range(sequences):
        sequence = render_colon_sequence(seed=index, num_frames=frames, height=size, width=size)
        write_simcol_sequence(root / f"SyntheticColon_{'I' * (index + 1)}", f"S{index + 1}", sequence.images,
                              sequence.depth, sequence.world_from_cam, sequence.K[0])
        rendered.append(sequence)
    return rendered


def write_colon_frames(folder, count: int = 6, size: int = 64):
    """One rendered synthetic colon sequence as a plain folder of PNG frames (no ground truth); returns it."""
    import cv2
    from geoadapt.data.synthetic.colon import render_colon_sequence

    folder.mkdir(parents=True, exist_ok=True)
    sequence = render_colon_sequence(seed=3, num_frames=count, height=size, width=size)
    for t, image in enumerate(sequence.images):
        cv2.imwrite(str(folder / f"colon_{t:04d}.png"), (image[..., ::-1] * 255).round().astype(np.uint8))
    return folder


def write_recipe(path, size, **data_options):
    """A minimal recipe file at ``path``: ``dust3r_tiny`` without weights or adapters, ``data.size = size``."""
    import yaml

    data = {"name": "simcol3d", "root": "unused", "size": size, **data_options}
    path.write_text(yaml.safe_dump({"backbone": {"name": "dust3r_tiny", "pretrained": None},
                                    "objective": {"name": "colonadapter"}, "data": data, "train": {"steps": 1}}))
    return path


def toy_intrinsics(height: int, width: int) -> torch.Tensor:
    focal = 0.9 * max(height, width)
    return torch.tensor([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1]], dtype=torch.float64)


def toy_pose(sequence: int, frame: int) -> torch.Tensor:
    """A camera moving forward and sideways with a slow yaw; each sequence starts elsewhere."""
    pose = torch.eye(4, dtype=torch.float64)
    pose[:3, :3] = axis_angle_to_matrix(torch.tensor([0.0, 0.02 * frame + 0.1 * sequence, 0.01 * frame],
                                                     dtype=torch.float64))
    pose[:3, 3] = torch.tensor([0.15 * frame + sequence, 0.05 * frame, 0.3 * frame], dtype=torch.float64)
    return pose


def render(world_from_cam: torch.Tensor, K: torch.Tensor, height: int, width: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """``(image [3, H, W] in [0, 1], depth [H, W])`` of the textured plane."""
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64),
                          indexing="ij")
    rays = torch.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], torch.ones_like(u)], dim=-1)
    rotation, centre = world_from_cam[:3, :3], world_from_cam[:3, 3]
    world_rays = rays @ rotation.T
    distance = (PLANE_Z - centre[2] + PLANE_SLOPE * centre[0]) / (world_rays[..., 2] - PLANE_SLOPE * world_rays[..., 0])
    hit = centre + distance[..., None] * world_rays
    x, y = hit[..., 0], hit[..., 1]
    image = torch.stack([0.5 + 0.4 * torch.sin(3.1 * x + 1.3 * y), 0.5 + 0.4 * torch.sin(2.3 * y - 0.7 * x),
                         0.5 + 0.4 * torch.cos(1.7 * x * y / 4 + 2.0 * y)], dim=0)
    return image.float(), distance  # the rays have z = 1, so the ray parameter is the z-depth


@dataclass
class ToyPlane(Dataset):
    offsets: Tuple[int, ...] = (0, 1)
    sequences: int = 2
    frames: int = 8
    size: Tuple[int, int] = (64, 64)

    def __post_init__(self) -> None:
        span = max(self.offsets) - min(self.offsets)
        self.index = [(s, t) for s in range(self.sequences) for t in range(-min(self.offsets), self.frames - max(self.offsets))]
        assert span < self.frames

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, item: int):
        sequence, centre = self.index[item]
        height, width = self.size
        K = toy_intrinsics(height, width)
        frames = [centre + o for o in self.offsets]
        poses = [toy_pose(sequence, f) for f in frames]
        rendered = [render(pose, K, height, width) for pose in poses]
        return {"images": torch.stack([r[0] for r in rendered]), "offsets": torch.tensor(self.offsets),
                "K": K.float().expand(len(frames), 3, 3).clone(),
                "depth": torch.stack([r[1] for r in rendered]).float(),
                "world_from_cam": torch.stack(poses).float(), "sequence": f"plane{sequence}",
                "frame_index": torch.tensor(frames)}


@dataclass(frozen=True)
class ToyPlaneSpec:
    units: str = "m"
    depth_cap: float = 50.0

    def open(self, root, split=None, offsets: Sequence[int] = (0, 1), sequences: int = 2, frames: int = 8,
             size: Tuple[int, int] = (64, 64)) -> ToyPlane:
        return ToyPlane(tuple(offsets), sequences, frames, tuple(size))


DATASETS.register("toy_plane", override=True)(ToyPlaneSpec())
