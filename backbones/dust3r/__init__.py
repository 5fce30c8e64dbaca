"""The DUSt3R family: official-checkpoint compatible ``AsymmetricCroCo3DStereo`` (see :mod:`.model`)."""

from .config import ConfigError, Dust3rConfig, parse_constructor_string
from .loading import read_dust3r_checkpoint
from .model import Dust3rBackbone, normalise_images
from .presets import PRESETS, fitting_presets
from .procedural import procedural_state_dict
from . import export  # noqa: F401,E402  (registers the dust3r-pth export format)

__all__ = ["Dust3rBackbone", "Dust3rConfig", "ConfigError", "parse_constructor_string", "read_dust3r_checkpoint",
           "normalise_images", "PRESETS", "fitting_presets", "procedural_state_dict"]
