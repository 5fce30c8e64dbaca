"""Helpers shared by the loss plug-ins: guarded masked means and the function/module twin base class."""

from __future__ import annotations

import inspect
from typing import Any, Callable, ClassVar, Dict, Optional, Tuple

import torch
from torch import nn

__all__ = ["masked_mean", "mean_distance", "LossModule", "Terms"]

Terms = Dict[str, torch.Tensor]
"""Named scalar terms for logging (detached 0-dim tensors)."""


def masked_mean(values: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Mean of ``values [B, ...]`` over the pixels where ``mask`` (same shape, bool or float weights) is set.

    An empty mask gives 0 (still attached to the graph of ``values``), never NaN.
    """
    if mask is None:
        return values.mean()
    if mask.dtype == torch.bool:
        # where, not a product: a non-finite value outside the mask must not leak in as NaN.
        return torch.where(mask, values, torch.zeros_like(values)).sum() / mask.sum().clamp(min=1)
    return (values * mask).sum() / mask.sum().clamp(min=1e-8)


def mean_distance(points: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Per sample, the mean distance to the origin of the valid points of all views together (DUSt3R 'avg_dis').

    Args:
        points: ``[B, S, H, W, 3]``; valid: ``[B, S, H, W]`` bool.

    Returns:
        ``[B]``, at least 1e-8 (invalid points, even NaN ones, do not count).
    """
    zeroed = torch.where(valid.unsqueeze(-1), points, torch.zeros_like(points))
    dims = tuple(range(1, valid.dim()))
    total = zeroed.norm(dim=-1).sum(dim=dims)
    return (total / (valid.to(points.dtype).sum(dim=dims) + 1e-8)).clamp(min=1e-8)


class LossModule(nn.Module):
    """Module twin of a pure loss function: stores the function's keyword options, calls it in ``forward``.

    Subclasses set ``function``; their constructor takes that function's keyword-only options (with its defaults)
    and ``forward(*tensors)`` returns what the function returns, ``(loss, terms)``.
    """

    function: ClassVar[Callable[..., Tuple[torch.Tensor, Terms]]]

    def __init__(self, **options: Any) -> None:
        super().__init__()
        parameters = inspect.signature(type(self).function).parameters
        allowed = {name for name, p in parameters.items() if p.kind is inspect.Parameter.KEYWORD_ONLY}
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise TypeError(f"{type(self).__name__} got unknown option(s) {', '.join(unknown)}; "
                            f"valid options: {', '.join(sorted(allowed)) or '(none)'}")
        self.options = options

    def forward(self, *tensors: Any, **kwargs: Any) -> Tuple[torch.Tensor, Terms]:
        return type(self).function(*tensors, **{**self.options, **kwargs})

    def extra_repr(self) -> str:
        return ", ".join(f"{name}={value!r}" for name, value in self.options.items())
