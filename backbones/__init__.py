"""Backbone families, one sub-package each. Importing this package registers every built-in preset."""

from . import dust3r  # noqa: F401  (registers the DUSt3R presets)
from . import vggt  # noqa: F401  (registers the VGGT presets)
from . import pi3  # noqa: F401  (registers the π³ presets)
from . import mast3r  # noqa: F401  (registers the MASt3R presets)
