"""What ``layers=`` means, for every geoadapt adapter: the one place that interprets it.

Peft's ``layers_to_transform=5`` means "only layer 5", timm's ``indices=5`` "the last 5"; ColonAdapter (and
geoadapt) mean **the first 5**. An explicit list names block indices.
"""

from __future__ import annotations

import numbers
from typing import Optional, Sequence, Tuple, Union

__all__ = ["LayersSpec", "resolve_layers"]

LayersSpec = Union[None, int, Sequence[int]]


def resolve_layers(layers: LayersSpec, num_blocks: int, *, name: str = "layers",
                   where: str = "the backbone") -> Tuple[int, ...]:
    """Turn a ``layers`` argument into sorted block indices.

    Args:
        layers: None (every block), an int N (blocks ``0 .. N-1``) or a sequence of block indices.
        num_blocks: how many blocks there are to choose from.
        name: the argument's name, for errors.
        where: what the blocks belong to, for errors (``"the injection sites of DUSt3R"``).

    Returns:
        the selected block indices, sorted and unique.

    Raises:
        TypeError: ``layers`` is neither None, an int nor a sequence of ints.
        ValueError: a count or an index outside the valid range (the message names the range).
    """
    valid = (f"an int N in 1..{num_blocks} (the first N blocks) or a list of block indices in 0..{num_blocks - 1} "
             f"({where}: {num_blocks} blocks)")
    if num_blocks < 1:
        raise ValueError(f"{name}: {where} has no blocks to choose from")
    if layers is None:
        return tuple(range(num_blocks))
    if isinstance(layers, bool) or isinstance(layers, (str, bytes)):
        raise TypeError(f"{name} must be {valid}; got {layers!r}")
    if isinstance(layers, numbers.Integral):
        if not 1 <= layers <= num_blocks:
            raise ValueError(f"{name}={layers} is out of range: expected {valid}")
        return tuple(range(int(layers)))
    try:
        indices = list(layers)
    except TypeError:
        raise TypeError(f"{name} must be {valid}; got {type(layers).__name__}") from None
    if not indices:
        raise ValueError(f"{name} is an empty list: expected {valid}")
    for index in indices:
        if isinstance(index, bool) or not isinstance(index, numbers.Integral):
            raise TypeError(f"{name} must hold ints; got {index!r} in {layers!r}")
        if not 0 <= index < num_blocks:
            raise ValueError(f"{name} holds block index {index}, out of range: expected {valid}")
    if len(set(indices)) != len(indices):
        raise ValueError(f"{name} lists a block twice: {list(layers)}")
    return tuple(sorted(int(i) for i in indices))


def layers_record(layers: LayersSpec) -> Optional[Union[int, list]]:
    """``layers`` as plain JSON (None, an int or a list of ints), for adapter records."""
    if layers is None or isinstance(layers, numbers.Integral):
        return None if layers is None else int(layers)
    return [int(i) for i in layers]
