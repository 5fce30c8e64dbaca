"""Declarative checks of user input, raising errors that name the argument, what was received and what was expected.

Never use a bare ``assert`` on user input (it vanishes under ``python -O``): call these instead.

Example:
    >>> import torch
    >>> check_shape(torch.zeros(2, 2, 3, 224, 224), "images", "B S 3 H W")
    {'B': 2, 'S': 2, 'H': 224, 'W': 224}
"""

from __future__ import annotations

import math
from typing import Dict, Iterable, Optional, Sequence, Union

import torch

__all__ = [
    "ShapeError",
    "check_shape",
    "check_same_shape",
    "check_images",
    "check_multiple_of",
    "check_in_range",
    "check_choice",
]


class ShapeError(ValueError):
    """A tensor whose shape is not the one expected."""


def _spec_tokens(spec: Union[str, Sequence[Union[str, int]]]) -> list:
    tokens = spec.replace("[", " ").replace("]", " ").replace(",", " ").split() if isinstance(spec, str) else spec
    return [int(t) if isinstance(t, str) and t.isdigit() else t for t in tokens]


def _format_spec(tokens: Iterable[Union[str, int]]) -> str:
    return "[" + ", ".join(str(t) for t in tokens) + "]"


def check_shape(tensor: object, name: str, spec: Union[str, Sequence[Union[str, int]]],
                dims: Optional[Dict[str, int]] = None) -> Dict[str, int]:
    """Check that ``tensor`` is a tensor of the shape ``spec`` and return the named sizes.

    Args:
        tensor: the value to check.
        name: the argument's name, used in the error.
        spec: the expected shape, e.g. ``"B S 3 H W"`` or ``"[B, H, W, 3]"``: integers are exact sizes, names
            bind to whatever size they first meet (a name used twice must match), ``*`` matches any one size,
            and a leading ``...`` any number of leading dimensions.
        dims: sizes bound by earlier checks (for example ``{"B": 2}``); updated and returned.

    Returns:
        the mapping from dimension names to sizes.

    Raises:
        TypeError: ``tensor`` is not a torch.Tensor.
        ShapeError: the rank or a size does not match.
    """
    tokens = _spec_tokens(spec)
    dims = {} if dims is None else dims
    if not isinstance(tensor, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor of shape {_format_spec(tokens)}, got {type(tensor).__name__}")
    shape = tuple(tensor.shape)
    expected = _format_spec(tokens)
    if tokens and tokens[0] == "...":
        tokens = tokens[1:]
        if len(shape) < len(tokens):
            raise ShapeError(f"{name} must have shape {expected}, got {list(shape)}")
        shape = shape[len(shape) - len(tokens):]
    elif len(shape) != len(tokens):
        raise ShapeError(f"{name} must have shape {expected} ({len(tokens)} dims), got {list(shape)} "
                         f"({len(shape)} dims)")
    for token, size in zip(tokens, shape):
        if token == "*":
            continue
        if isinstance(token, int):
            if size != token:
                raise ShapeError(f"{name} must have shape {expected}, got {list(tensor.shape)}")
        elif token in dims:
            if dims[token] != size:
                raise ShapeError(f"{name} must have shape {expected} with {token}={dims[token]}, "
                                 f"got {list(tensor.shape)}")
        else:
            dims[token] = size
    return dims


def check_same_shape(a: torch.Tensor, b: torch.Tensor, name_a: str, name_b: str) -> None:
    """Raise ShapeError unless ``a`` and ``b`` have the same shape."""
    if tuple(a.shape) != tuple(b.shape):
        raise ShapeError(f"{name_a} and {name_b} must have the same shape, got {list(a.shape)} and {list(b.shape)}")


def check_multiple_of(value: int, factor: int, name: str) -> None:
    """Raise ValueError unless ``value`` is a positive multiple of ``factor``."""
    if value <= 0 or value % factor:
        lower = max(factor, value // factor * factor)
        raise ValueError(f"{name} must be a positive multiple of {factor}, got {value} (nearest: {lower} or "
                         f"{lower + factor})")


def check_in_range(value: float, name: str, low: Optional[float] = None, high: Optional[float] = None,
                   *, low_inclusive: bool = True, high_inclusive: bool = True) -> None:
    """Raise ValueError unless ``value`` is finite and ``low <= value <= high`` (bounds optional; inclusivity
    configurable): NaN fails no comparison, so it is refused first."""
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value}")
    too_low = low is not None and (value < low if low_inclusive else value <= low)
    too_high = high is not None and (value > high if high_inclusive else value >= high)
    if too_low or too_high:
        left = "[" if low_inclusive else "("
        right = "]" if high_inclusive else ")"
        interval = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}{right}"
        raise ValueError(f"{name} must be in {interval}, got {value}")


def _check_finite_views(images: torch.Tensor, name: str) -> None:
    """Refuse NaN/inf pixels of ``images [B, S, 3, H, W]``: one NaN spreads to every output point of a pass."""
    bad = (~torch.isfinite(images)).flatten(2).sum(dim=(0, 2))  # [S]
    if bool(bad.any()):
        views = ", ".join(f"view {view}: {int(count)}" for view, count in enumerate(bad.tolist()) if count)
        raise ValueError(f"{name} holds NaN or inf pixel values ({views} of {images[:, 0].numel()} values per "
                         "view); fix or drop those frames")


def check_choice(value: object, name: str, choices: Sequence[object]) -> None:
    """Raise ValueError unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(repr(c) for c in choices)}; got {value!r}")


def check_images(images: object, name: str = "images", *, views: Optional[int] = None,
                 patch_size: Optional[int] = None, min_views: int = 1) -> Dict[str, int]:
    """Check a backbone input: float ``[B, S, 3, H, W]`` RGB in [0, 1].

    Args:
        images: the tensor to check.
        name: the argument's name, used in the error.
        views: the exact number of views S required (DUSt3R: 2), or None for any S >= ``min_views``.
        patch_size: when given, H and W must be multiples of it.
        min_views: the smallest S accepted when ``views`` is None.

    Returns:
        ``{"B": ..., "S": ..., "H": ..., "W": ...}``.

    Raises:
        TypeError, ShapeError, ValueError: naming what was received and what is expected.
    """
    dims = check_shape(images, name, "B S C H W")
    if dims["C"] != 3:
        raise ShapeError(f"{name} must have 3 (RGB) channels at dim 2 of [B, S, 3, H, W], got {dims['C']} "
                         f"(shape {list(images.shape)})")
    if views is not None and dims["S"] != views:
        raise ShapeError(f"{name} must hold exactly {views} views (shape [B, {views}, 3, H, W]), got S={dims['S']} "
                         f"(shape {list(images.shape)})")
    if dims["S"] < min_views:
        raise ShapeError(f"{name} must hold at least {min_views} view(s), got S={dims['S']} "
                         f"(shape {list(images.shape)})")
    if not torch.is_floating_point(images):
        raise TypeError(f"{name} must be a floating-point tensor with RGB values in [0, 1], got dtype {images.dtype}; "
                        "convert uint8 frames with images.float() / 255")
    if patch_size is not None:
        for side in ("H", "W"):
            check_multiple_of(dims[side], patch_size, f"{name} side {side} (shape {list(images.shape)})")
    if images.numel() and images.device.type != "meta":  # meta tensors (FLOP counting) hold no values
        _check_finite_views(images, name)
        low, high = float(images.min()), float(images.max())
        # A little slack for resampling overshoot; 0..255 frames or [-1, 1]-normalised ones are far outside it.
        if low < -0.05 or high > 1.05:
            raise ValueError(f"{name} must hold RGB values in [0, 1], got values in [{low:.3g}, {high:.3g}]; "
                             "divide 0..255 frames by 255, and pass images before any normalisation (each backbone "
                             "normalises inside)")
    del dims["C"]
    return dims
