"""The MASt3R family (``naver/mast3r``): DUSt3R with the ``catmlp+dpt`` descriptor head, official-checkpoint
compatible. Presets: ``mast3r`` (any ``AsymmetricMASt3R``), ``mast3r_vitl_512_catmlpdpt_metric``, ``mast3r_tiny``.
"""

from . import presets  # noqa: F401  (registers the presets)
from .config import Mast3rConfig
from .heads import LocalFeatureDPTHead
from .model import Mast3rBackbone
from .presets import PRESETS

__all__ = ["Mast3rBackbone", "Mast3rConfig", "LocalFeatureDPTHead", "PRESETS"]
