"""``Mast3rBackbone``: MASt3R (``AsymmetricMASt3R``), DUSt3R's pair network with the ``catmlp+dpt`` head.

Everything but the heads is :class:`~geoadapt.backbones.dust3r.model.Dust3rBackbone` (encoder, both decoders,
injection sites, both-orders pass); each head is a
:class:`~geoadapt.backbones.mast3r.heads.LocalFeatureDPTHead`.

``forward(images [B, 2, 3, H, W] in [0, 1])`` returns a :class:`~geoadapt.output.GeometryOutput` with DUSt3R's
``points`` (both views in view 0's frame) and ``conf`` (``1 + exp``, >= 1), plus ``extras``: the official
``desc [B, 2, H, W, desc_dim]`` (unit L2 norm) and ``desc_conf [B, 2, H, W]``. :meth:`forward_official` returns
the official ``(res1, res2)`` dictionaries with their keys and order.
"""

from __future__ import annotations

from torch import nn

from ..dust3r.model import Dust3rBackbone
from .config import Mast3rConfig
from .heads import LocalFeatureDPTHead

__all__ = ["Mast3rBackbone"]


class Mast3rBackbone(Dust3rBackbone):
    """MASt3R with the official module and parameter names (``downstream_head{1,2}.dpt.*`` and
    ``downstream_head{1,2}.head_local_features.*`` on top of DUSt3R's)."""

    family = "mast3r"
    config_class = Mast3rConfig

    @staticmethod
    def build_head(config: Mast3rConfig) -> nn.Module:
        return LocalFeatureDPTHead(config)
