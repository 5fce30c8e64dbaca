"""``SnippetDataset``: snippets of adjacent frames (t-1, t, t+1 by default) as sample dicts, never across sequences.

A sample (docs/explanation/architecture.md, "Data"):

    images          [T, 3, H, W] float32 in [0, 1], in the order of ``offsets``
    offsets         [T] long, frame offsets relative to the centre frame t (times ``stride``)
    K               [T, 3, 3] float32 pinhole intrinsics at this resolution
    depth           [T, H, W] float32, data-set units, 0 = invalid        (only when the data set has depth)
    world_from_cam  [T, 4, 4] float32 camera-to-world, OpenCV axes          (only when it has poses)
    sequence        str
    frame_index     [T] long, the frame numbers of the files

torch's default collate stacks them (``sequence`` becomes a list of str).
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch
from torch.utils.data import Dataset

from .sequence import FrameSequence
from .transforms import fit_snippet, hflip_snippet, relight_snippet

__all__ = ["SnippetDataset"]


class SnippetDataset(Dataset):
    """Snippets sampled from a list of sequences.

    Args:
        sequences: the sequences (from a loader or ``FrameSequence`` built in memory).
        offsets: frame offsets of a snippet relative to its centre frame, e.g. ``(-1, 0, 1)``, ``(0, 1)`` for pairs.
        stride: spacing of neighbouring snippet frames (offset 1 means ``stride`` frames later).
        step: spacing between successive snippets' centre frames (subsample a long video).
        both_orders: also list every snippet reversed (offsets reversed, frames in reverse time order).
        size, keep_aspect, patch_size: see ``fit_snippet`` (K follows every resize and crop).
        flip_probability: chance of a horizontal flip (K and poses stay consistent; see ``hflip_snippet``).
        relight_probability: chance of a smooth random gain field on every frame (``relight_snippet``), so that
            brightness carries no depth (for pretraining on scenes lit by lamps in the world).
        ground_truth: include depth and poses when the sequences have them.
        units: the data set's unit, kept as the attribute ``units``.
    """

    def __init__(self, sequences: Sequence[FrameSequence], offsets: Sequence[int] = (-1, 0, 1), stride: int = 1,
                 step: int = 1, both_orders: bool = False, size: Union[None, int, Tuple[int, int]] = None,
                 keep_aspect: bool = True, patch_size: Optional[int] = None, flip_probability: float = 0.0,
                 relight_probability: float = 0.0, ground_truth: bool = True, units: str = "mm") -> None:
        offsets = tuple(int(o) for o in offsets)
        if not offsets or len(set(offsets)) != len(offsets):
            raise ValueError(f"offsets must be distinct frame offsets such as (-1, 0, 1), got {offsets}")
        for name, value in (("stride", stride), ("step", step)):
            if int(value) < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
        for name, value in (("flip_probability", flip_probability), ("relight_probability", relight_probability)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        self.sequences = list(sequences)
        if not self.sequences:
            raise ValueError("SnippetDataset needs at least one sequence")
        self.offsets, self.stride, self.step = offsets, int(stride), int(step)
        self.size, self.keep_aspect, self.patch_size = size, keep_aspect, patch_size
        self.flip_probability, self.relight_probability = flip_probability, relight_probability
        self.ground_truth, self.units = ground_truth, units
        low, high = min(offsets) * self.stride, max(offsets) * self.stride
        self._index: List[Tuple[int, int, bool]] = []
        for sequence_id, sequence in enumerate(self.sequences):
            for centre in range(-low, len(sequence) - high, self.step):
                self._index.append((sequence_id, centre, False))
                if both_orders:
                    self._index.append((sequence_id, centre, True))
        if not self._index:
            lengths = ", ".join(f"{s.name}: {len(s)}" for s in self.sequences)
            raise ValueError(f"no snippet with offsets {offsets} x stride {stride} fits in any sequence "
                             f"(frames per sequence: {lengths})")

    def __len__(self) -> int:
        return len(self._index)

    def snippet_frames(self, item: int) -> Tuple[FrameSequence, List[int], List[int]]:
        """``(sequence, positions in it, offsets)`` of snippet ``item``, before loading anything."""
        sequence_id, centre, reverse = self._index[item]
        offsets = list(reversed(self.offsets)) if reverse else list(self.offsets)
        return self.sequences[sequence_id], [centre + o * self.stride for o in offsets], offsets

    def __getitem__(self, item: int) -> Dict[str, object]:
        if not -len(self) <= item < len(self):
            raise IndexError(f"snippet index {item} out of range for {len(self)} snippets")
        sequence, positions, offsets = self.snippet_frames(item % len(self))
        want_depth = self.ground_truth and sequence.has_depth
        frames = [sequence.load(p, with_depth=want_depth) for p in positions]
        sample: Dict[str, object] = {
            "images": torch.from_numpy(np.stack([f[0] for f in frames])).permute(0, 3, 1, 2).contiguous(),
            "offsets": torch.tensor(offsets, dtype=torch.long),
            "K": self._intrinsics(sequence, positions),
            "sequence": sequence.name,
            "frame_index": torch.from_numpy(sequence.frame_indices[positions].copy()),
        }
        if want_depth:
            sample["depth"] = torch.from_numpy(np.stack([f[1] for f in frames])).float()
        if self.ground_truth and sequence.has_poses:
            sample["world_from_cam"] = torch.from_numpy(sequence.world_from_cam[positions])
        sample = fit_snippet(sample, self.size, keep_aspect=self.keep_aspect, patch_size=self.patch_size)
        if self.flip_probability > 0 and float(torch.rand(())) < self.flip_probability:
            sample = hflip_snippet(sample)
        if self.relight_probability > 0 and float(torch.rand(())) < self.relight_probability:
            sample = relight_snippet(sample)
        sample["K"] = sample["K"].float()
        if "world_from_cam" in sample:
            sample["world_from_cam"] = sample["world_from_cam"].float()
        return sample

    @staticmethod
    def _intrinsics(sequence: FrameSequence, positions: List[int]) -> torch.Tensor:
        if sequence.K is None:
            # Unknown calibration: the conventional guess (focal = longer side, principal point at the centre),
            # so K always has the documented shape; such data sets say so in their registry entry.
            height, width = sequence.image_size
            guess = np.array([[max(height, width), 0, width / 2], [0, max(height, width), height / 2], [0, 0, 1]])
            return torch.from_numpy(np.repeat(guess[None], len(positions), axis=0))
        return torch.from_numpy(sequence.K[positions])
