"""Plug-ins: adapters (LoRA, DRM), the affiliation networks and the loss terms. Importing registers them."""

from . import affiliation, losses  # noqa: F401  (registers NETWORKS and LOSSES entries)
