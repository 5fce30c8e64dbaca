"""geoadapt: adapt ViT 3D-geometry foundation models to domains where they fail, from plain video.

Quick start::

    import geoadapt
    model = geoadapt.create_backbone("dust3r_tiny")
    out = model(images)            # images [B, 2, 3, H, W] in [0, 1] -> GeometryOutput
    geoadapt.attach_lora(model)    # adapters, in place (docs/explanation/adapters.md)
    geoadapt.attach_drm(model, layers=2)  # this tiny model has 2 decoder blocks; ColonAdapter uses layers=5

Conventions (camera axes, ``a_from_b`` transforms, depth = z): :mod:`geoadapt.conventions`.
"""

from .backbone_base import GeometryBackbone
from .factory import create_backbone, list_backbones
from .output import GeometryOutput
from .recipe import list_recipes
from .recipe import load_recipe
from .model_state import model_state
from .registry import load_entry_point_plugins

__version__ = "0.1.0"

# Built-ins register on import, so no user code depends on importing the right module first.
from . import backbones as _builtin_backbones  # noqa: E402,F401
from . import plugins as _builtin_plugins  # noqa: E402,F401
from . import data as _builtin_data  # noqa: E402,F401
from . import eval as _builtin_protocols  # noqa: E402,F401

from .plugins.adapter_io import load_adapters, merge_adapters, save_adapters  # noqa: E402
from .plugins.drm import attach_drm  # noqa: E402
from .plugins.lora import attach_lora  # noqa: E402
from .export import export_run  # noqa: E402
from .run import load_run  # noqa: E402

load_entry_point_plugins()

__all__ = [
    "GeometryBackbone",
    "GeometryOutput",
    "attach_drm",
    "attach_lora",
    "load_adapters",
    "merge_adapters",
    "save_adapters",
    "create_backbone",
    "list_backbones",
    "list_recipes",
    "load_recipe",
    "load_run",
    "model_state",
    "export_run",
    "__version__",
]
