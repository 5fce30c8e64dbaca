"""The π³ family (``yyfz233/Pi3``): official-checkpoint compatible reference-free multi-view geometry backbone.

Presets: ``pi3`` (the official size, or any nested config) and ``pi3_tiny``. See :mod:`.model` for the pipeline,
the output conventions and the injection sites, :mod:`.config` for the architecture description.
"""

from . import presets  # noqa: F401  (registers the presets)
from .config import PI3_CONFIG, resolve_config
from .model import Pi3Backbone, relative_to_first_view
from .presets import PI3_TINY_CONFIG, build_pi3, read_pi3_checkpoint

__all__ = ["Pi3Backbone", "PI3_CONFIG", "PI3_TINY_CONFIG", "resolve_config", "build_pi3", "read_pi3_checkpoint",
           "relative_to_first_view"]
