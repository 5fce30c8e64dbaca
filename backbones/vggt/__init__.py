"""The VGGT family (CVPR 2025, ``facebook/VGGT-1B``): official-checkpoint compatible multi-view geometry backbone.

Presets: ``vggt`` (family, nested config), ``vggt_1b``, ``vggt_tiny``. See :mod:`.model` for the output and
injection contract, :mod:`.config` for the architecture description, :mod:`.pose_encoding` for the camera
conventions.
"""

from . import export  # noqa: F401  (registers the vggt export format)
from . import presets  # noqa: F401  (registers the presets)
from .config import VGGT_1B_CONFIG, VGGTConfig
from .model import VGGTBackbone
from .pose_encoding import (closed_form_inverse_se3, extri_intri_to_pose_encoding, mat_to_quat,
                            pose_encoding_to_extri_intri, pose_encoding_to_world_from_cam, quat_to_mat)
from .presets import VGGT_TINY_CONFIG, build_vggt

__all__ = ["VGGTBackbone", "VGGT_1B_CONFIG", "VGGT_TINY_CONFIG", "VGGTConfig", "build_vggt",
           "pose_encoding_to_extri_intri", "extri_intri_to_pose_encoding", "pose_encoding_to_world_from_cam",
           "quat_to_mat", "mat_to_quat", "closed_form_inverse_se3"]
