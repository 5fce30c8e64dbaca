"""Shape checks for ``[B, ..., C]`` tensors (a batch first, any dims between), on top of :mod:`geoadapt.checks`."""

from __future__ import annotations

from typing import Dict, Optional

import torch

from geoadapt.checks import ShapeError, check_shape


def check_batched(tensor: object, name: str, last: int, dims: Optional[Dict[str, int]] = None) -> Dict[str, int]:
    """Check ``tensor`` is ``[B, ..., last]`` (at least 2 dims) and bind ``B``; returns ``dims``."""
    dims = {} if dims is None else dims
    check_shape(tensor, name, f"... {last}")
    if tensor.dim() < 2:
        raise ShapeError(f"{name} must have shape [B, ..., {last}], got {list(tensor.shape)}")
    batch = tensor.shape[0]
    if dims.setdefault("B", batch) != batch:
        raise ShapeError(f"{name} must have shape [B, ..., {last}] with B={dims['B']}, got {list(tensor.shape)}")
    return dims


def check_floating(tensor: torch.Tensor, name: str) -> None:
    """Raise TypeError unless ``tensor`` is floating point."""
    if not torch.is_floating_point(tensor):
        raise TypeError(f"{name} must be a floating-point tensor, got dtype {tensor.dtype}")
