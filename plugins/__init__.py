"""Plug-ins: adapters (LoRA, DRM), the affiliation networks and the loss terms. Importing registers them."""

from . import affiliation, losses  # noqa: F401  (registers NETWORKS and LOSSES entries)
from . import drm, lora  # noqa: F401  (registers ADAPTERS "drm" and "lora")
