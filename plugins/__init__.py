"""Plug-ins: adapters (LoRA, DRM), the affiliation networks, the loss terms and the objectives. Importing registers
them."""

from . import affiliation, losses, objectives  # noqa: F401  (registers NETWORKS, LOSSES, OBJECTIVES entries)
from . import drm, lora  # noqa: F401  (registers ADAPTERS "drm" and "lora")
