"""``GeometryBackbone``: the base class of every backbone, and the contract adapters use to inject features.

A backbone is an ``nn.Module`` whose ``forward(images [B, S, 3, H, W] in [0, 1])`` returns a
:class:`~geoadapt.output.GeometryOutput`. Besides that it declares *injection sites*: the places in its
token pipeline where an adapter such as the Detail Restoration Module may add patch-grid features.

The injection contract, in one place:

1. ``backbone.injection_sites()`` lists the sites in forward order. Each has an ``index`` (its position in
   that list), a ``name`` (e.g. ``"decoder_embed"``, ``"dec_blocks.3"``), the token width ``dim``, and
   ``block``: the index of the block whose output it is, or None for a site before the first block (DUSt3R's
   ``decoder_embed`` output). ``layers=N`` in :func:`geoadapt.attach_drm` means "the site with ``block`` None,
   if any, plus blocks 0 .. N-1".
2. An adapter subclasses :class:`FeatureInjector` and is attached with ``backbone.add_injector(name, module)``;
   its parameters then live under that one prefix.
3. In ``forward``, for each image stream (a set of images whose tokens travel together, e.g. view 0 through
   DUSt3R's first decoder), the backbone calls ``encoded = self.encode_for_injection(images)`` once, and at each
   site ``tokens = self.inject(site, tokens, encoded, stream)``. ``tokens`` are patch tokens only,
   ``[N, h*w, C]`` row-major over the token grid, aligned with the ``[N, 3, H, W]`` images given to
   ``encode_for_injection``; the backbone strips and restores any camera / register tokens itself. With no
   injector attached both calls cost nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Dict, List, Optional, Sequence, Tuple

import torch
from torch import nn

from .output import GeometryOutput

__all__ = ["GeometryBackbone", "InjectionSite", "FeatureInjector", "batch_slice"]


@dataclass(frozen=True)
class InjectionSite:
    """A place where adapters may add features to a backbone's patch tokens.

    Attributes:
        index: position in ``backbone.injection_sites()`` (forward order).
        name: human-readable location, e.g. ``"decoder_embed"`` or ``"dec_blocks.3"``.
        dim: token width at this site.
        block: index of the block whose output this is; None for a site before the first block.
    """

    index: int
    name: str
    dim: int
    block: Optional[int]


class FeatureInjector(nn.Module):
    """Base class of adapters that add image features at injection sites (see the module docstring)."""

    def encode(self, images: torch.Tensor, grid: Tuple[int, int]) -> Any:
        """Compute whatever ``inject`` needs from ``images [N, 3, H, W]`` in [0, 1] for a ``grid = (h, w)`` of tokens."""
        raise NotImplementedError

    def inject(self, site: InjectionSite, tokens: torch.Tensor, encoded: Any, stream: int) -> torch.Tensor:
        """Return the new ``tokens [N, h*w, C]`` at ``site`` for image stream ``stream``."""
        raise NotImplementedError


def batch_slice(value: Any, rows: slice) -> Any:
    """``value`` with every tensor (also inside dicts and lists, e.g. ``extras``) cut to ``rows`` of its batch dim."""
    if isinstance(value, torch.Tensor):
        return value[rows]
    if isinstance(value, dict):
        return {key: batch_slice(item, rows) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(batch_slice(item, rows) for item in value)
    return value


class GeometryBackbone(nn.Module):
    """Base class of geoadapt backbones.

    Subclasses set ``family``, store their resolved constructor arguments in ``self.config`` (so an adapter file
    can name what it was trained on), implement ``forward`` and, if adapters may inject features,
    ``injection_sites`` plus calls to :meth:`encode_for_injection` and :meth:`inject` in their forward.
    """

    family: ClassVar[str] = ""
    multi_view: ClassVar[bool] = False
    """True when ``forward`` takes any number of views S at once (all points in view 0's frame, VGGT-style), so
    long videos run on chunks of frames (:func:`geoadapt.infer.reconstruct_video`); False for pair models."""

    def __init__(self) -> None:
        super().__init__()
        self.preset: Optional[str] = None
        self.config: Dict[str, Any] = {}
        self._injector_names: List[str] = []

    @property
    def patch_size(self) -> int:
        raise NotImplementedError

    def forward(self, images: torch.Tensor) -> GeometryOutput:  # pragma: no cover - abstract
        raise NotImplementedError

    def forward_both_orders(self, images: torch.Tensor) -> Tuple[GeometryOutput, GeometryOutput]:
        """Run the pair ``images [B, 2, 3, H, W]`` in both orders, (0, 1) and (1, 0), in one batch.

        Returns ``(forward, reverse)``: ``forward`` holds X^(0;0), X^(1;0) (points in view 0's frame), ``reverse``
        holds X^(1;1), X^(0;1) (points in view 1's frame): the four point maps of a bidirectional pass.
        Families may override this to share work between the orders (DUSt3R encodes each image once).
        """
        both = self(torch.cat([images, images.flip(1)], dim=0))
        batch = images.shape[0]
        first = {name: batch_slice(value, slice(0, batch)) for name, value in vars(both).items()}
        second = {name: batch_slice(value, slice(batch, None)) for name, value in vars(both).items()}
        return GeometryOutput(**first), GeometryOutput(**second)

    def cast_images(self, images: torch.Tensor) -> torch.Tensor:
        """Checked ``images [B, S, 3, H, W]`` in the dtype of the model's weights: float64 or bfloat16 frames
        would otherwise meet float32 biases in the patch embedding (a no-op when the dtypes match)."""
        weight = next(self.parameters(), None)
        return images if weight is None or images.dtype == weight.dtype else images.to(weight.dtype)

    def token_grid(self, height: int, width: int) -> Tuple[int, int]:
        """The ``(h, w)`` grid of patch tokens for an ``H x W`` input."""
        return height // self.patch_size, width // self.patch_size

    def injection_sites(self) -> Tuple[InjectionSite, ...]:
        """The sites adapters may inject into, in forward order (none by default)."""
        return ()

    def add_injector(self, name: str, injector: FeatureInjector) -> None:
        """Attach ``injector`` as the sub-module ``name``; it is called at every site from then on."""
        if hasattr(self, name):
            raise ValueError(f"{type(self).__name__} already has an attribute {name!r}; "
                             "is this adapter attached already?")
        if not self.injection_sites():
            raise ValueError(f"{type(self).__name__} exposes no injection sites, so feature adapters cannot attach")
        self.add_module(name, injector)
        self._injector_names.append(name)

    def injectors(self) -> Sequence[FeatureInjector]:
        return [getattr(self, name) for name in self._injector_names]

    def encode_for_injection(self, images: torch.Tensor) -> List[Any]:
        """Run each attached injector's ``encode`` on one stream's ``images [N, 3, H, W]`` in [0, 1]."""
        if not self._injector_names:
            return []
        grid = self.token_grid(*images.shape[-2:])
        return [injector.encode(images, grid) for injector in self.injectors()]

    def inject(self, site: InjectionSite, tokens: torch.Tensor, encoded: List[Any], stream: int) -> torch.Tensor:
        """Apply every attached injector at ``site`` to ``tokens [N, h*w, C]`` (identity when none is attached)."""
        for injector, features in zip(self.injectors(), encoded):
            tokens = injector.inject(site, tokens, features, stream)
        return tokens
