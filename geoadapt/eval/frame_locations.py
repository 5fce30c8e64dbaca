"""Where each frame of an evaluation pass can be read again (sample index, position in it), so that the pose clips
re-read a few frames after the streaming pass instead of keeping any."""

from __future__ import annotations

from typing import Dict, List, Sequence, Tuple

import torch
from torch.utils.data import Dataset

__all__ = ["FrameLocations"]


class FrameLocations:
    """Filled batch by batch during the pass (:meth:`add`); then :meth:`sequences` and :meth:`load`."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset
        self.places: Dict[str, Dict[int, Tuple[int, int]]] = {}
        self.count = 0

    def add(self, sequences: Sequence[str], frame_index: torch.Tensor, positions: Tuple[int, int]) -> None:
        """Record the next ``len(sequences)`` samples: ``frame_index [B, 2]`` of the frames at ``positions``."""
        for k, name in enumerate(sequences):
            frames = self.places.setdefault(name, {})
            for column, position in enumerate(positions):
                frames.setdefault(int(frame_index[k, column]), (self.count + k, position))
        self.count += len(sequences)

    def sequences(self) -> Dict[str, List[int]]:
        """The frame indices seen per sequence."""
        return {name: list(frames) for name, frames in self.places.items()}

    def load(self, name: str, frames: Sequence[int]) -> Tuple[torch.Tensor, torch.Tensor]:
        """``(images [n, 3, H, W], world_from_cam [n, 4, 4])`` of ``frames`` of sequence ``name``."""
        images, poses = [], []
        for frame in frames:
            index, position = self.places[name][frame]
            sample = self.dataset[index]
            images.append(sample["images"][position])
            poses.append(sample["world_from_cam"][position])
        return torch.stack(images), torch.stack(poses)
