"""Deterministic weights from key names (the golden cases' "procedural weights", see the reference README).

Every tensor is generated from ``salt + "/" + key`` by a splitmix64 counter hash in exact integer arithmetic, so
any platform gets the same bits: random-looking weights with nothing at exactly 0 or 1, for parity tests of
models too large to store (the DPT heads).
"""

from __future__ import annotations

import hashlib
import math
from typing import Dict, Mapping, Optional, Sequence

import numpy as np
import torch

__all__ = ["procedural_tensor", "procedural_state_dict"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def _uniform(seed_text: str, count: int) -> np.ndarray:
    """``count`` float64 values in (-1, 1) from the splitmix64 stream seeded by SHA-256 of ``seed_text``."""
    seed = np.uint64(int.from_bytes(hashlib.sha256(seed_text.encode("utf-8")).digest()[:8], "little"))
    with np.errstate(over="ignore"):  # the arithmetic is meant to wrap mod 2**64
        z = seed + np.arange(1, count + 1, dtype=np.uint64) * _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _MIX1
        z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    return ((z >> np.uint64(40)).astype(np.float64) + 0.5) / 8388608.0 - 1.0


def procedural_tensor(key: str, shape: Sequence[int], salt: str) -> torch.Tensor:
    """The float32 tensor of ``shape`` for state-dict ``key`` (use the canonical key for aliases).

    Tensors of 2+ dims: ``u * g * sqrt(3 / fan)`` (fan = prod(shape[1:]), g = 0.85 for 4-D, else 1); 1-D
    ``*.weight``: ``1 + 0.2 u``; other 1-D: ``0.1 u``.
    """
    shape = tuple(int(s) for s in shape)
    u = _uniform(f"{salt}/{key}", math.prod(shape))
    if len(shape) >= 2:
        gain = 0.85 if len(shape) == 4 else 1.0
        values = u * gain * math.sqrt(3.0 / math.prod(shape[1:]))
    elif key.endswith(".weight"):
        values = 1.0 + 0.2 * u
    else:
        values = 0.1 * u
    return torch.from_numpy(values.astype(np.float32).reshape(shape))


def procedural_state_dict(shapes: Mapping[str, Sequence[int]], salt: str,
                          aliases: Optional[Mapping[str, str]] = None) -> Dict[str, torch.Tensor]:
    """Generate every entry of ``shapes`` (key -> shape, in order); ``aliases`` maps alias key -> canonical key."""
    aliases = aliases or {}
    return {key: procedural_tensor(aliases.get(key, key), shape, salt) for key, shape in shapes.items()}
