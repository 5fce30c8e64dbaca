"""Plug-ins: adapters (LoRA, DRM), the affiliation networks and the loss terms. Importing registers them."""
