"""The warning for an ImageNet-initialised encoder (the DRM's, the affiliation nets') that starts from random weights.

ColonAdapter starts every ResNet-18 from ImageNet; geoadapt downloads nothing, so without a local weights file
(timm or torchvision layout, ``.safetensors`` or ``.pth``: the ResNets name their tensors alike) the encoder
starts from random weights. That is said once per encoder and process, not at every model build of the run.
"""

from __future__ import annotations

import logging
from typing import Set, Tuple

__all__ = ["warn_random_encoder"]

logger = logging.getLogger(__name__)

_warned: Set[Tuple[str, str]] = set()


def warn_random_encoder(where: str, encoder: str, recipe_key: str) -> None:
    """Warn, once per process for ``(where, encoder)``, that ``encoder`` of ``where`` starts from random weights."""
    if (where, encoder) in _warned:
        return
    _warned.add((where, encoder))
    logger.warning("%s: the %s encoder starts from random weights, not ImageNet as in ColonAdapter; give a local "
                   "ImageNet weights file (timm or torchvision layout, .safetensors or .pth) in %s", where, encoder,
                   recipe_key)
