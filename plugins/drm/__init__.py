"""The Detail Restoration Module: :func:`attach_drm`, its fusion variants (``DRM_FUSIONS``) and config."""

from .drm import DRM_PREFIX, DetailRestorationModule, DRMConfig, LevelProjection, attach_drm, drm_schedule, install_drm
from .fusion import DRM_FUSIONS, CBAMFusion, FeatureExchangeFusion, ZeroConvFusion

__all__ = ["DRM_PREFIX", "DetailRestorationModule", "DRMConfig", "LevelProjection", "attach_drm", "drm_schedule",
           "install_drm", "DRM_FUSIONS", "CBAMFusion", "FeatureExchangeFusion", "ZeroConvFusion"]
