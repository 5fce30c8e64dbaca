"""The interface of an evaluation protocol: an accumulator fed one batch of pair predictions at a time.

Protocols never hold frames: each keeps only per-image numbers (or a few 4 x 4 poses per frame), so a data set is
evaluated in one streaming pass whatever its length.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Dict, List, Optional, Tuple

import numpy as np
import torch

from .framing import Framing
from .pairs import PairPrediction

__all__ = ["PairBatch", "Protocol", "summarise"]


@dataclass
class PairBatch:
    """The ground truth of a batch of pairs (t, t') at the data set's own resolution (absent keys are None).

    Attributes:
        sequence: B sequence names.
        frame_index: ``[B, 2]`` indices of t and t'.
        depth: ``[B, H, W]`` ground-truth z-depth of frame t (0 where invalid).
        K: ``[B, 3, 3]`` ground-truth intrinsics of frame t at ``H x W``.
        world_from_cam: ``[B, 2, 4, 4]`` ground-truth poses of t and t'.
        framing: how the frames were brought to the model's input size.
    """

    sequence: List[str]
    frame_index: torch.Tensor
    framing: Framing
    depth: Optional[torch.Tensor] = None
    K: Optional[torch.Tensor] = None
    world_from_cam: Optional[torch.Tensor] = None


class Protocol:
    """Base class: ``update`` per batch, ``result`` at the end.

    Class attributes:
        name: the protocol's name in reports.
        requires: sample keys it needs (checked on the first sample, before any work starts).
        needs_poses: whether predictions must carry relative poses.
    """

    name: ClassVar[str] = ""
    requires: ClassVar[Tuple[str, ...]] = ()
    needs_poses: ClassVar[bool] = False

    def update(self, prediction: PairPrediction, batch: PairBatch) -> None:
        raise NotImplementedError

    def result(self) -> Dict[str, Any]:
        raise NotImplementedError


def summarise(rows: List[Dict[str, float]], keys: Tuple[str, ...]) -> Dict[str, float]:
    """The mean over ``rows`` of each of ``keys`` (rows are per-image or per-sequence results)."""
    return {key: float(np.mean([row[key] for row in rows])) for key in keys}
