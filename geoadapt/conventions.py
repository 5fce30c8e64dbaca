"""The conventions every geoadapt module follows. Other modules link here instead of restating them.

Camera axes
    OpenCV: x right, y down, z forward. Pixel (u, v) is (column, row); the pixel grid is the integer index
    (no +0.5), matching DUSt3R's and VGGT's official code. The default principal point is the image centre
    (W/2, H/2).

Transforms
    Every rigid or similarity transform is named ``a_from_b``: it maps coordinates expressed in frame ``b`` to
    frame ``a`` (``p_a = a_from_b @ p_b``). So ``world_from_cam`` is camera-to-world (its translation is the
    camera centre in world coordinates) and ``cam_from_world`` is the extrinsic matrix. Composition reads right
    to left: ``a_from_c = a_from_b @ b_from_c``. Transforms are ``[..., 4, 4]`` homogeneous matrices.

Depth
    Depth is z (the distance along the optical axis), never the ray length.

Images
    Backbone inputs are ``images [B, S, 3, H, W]``, RGB float in [0, 1]; each backbone applies its own
    normalisation inside. View 0 is the reference view: every backbone returns points in view 0's camera frame.

Units
    Whatever the data set uses, named in its loader's registry entry (SimCol3D and C3VD: millimetres).
    Models predict up to an unknown scale; evaluation aligns scale as each protocol says.

Shapes
    Docstrings write shapes as ``[B, H, W, 3]``: B batch, S views (frames), H x W pixels, N points.
"""

CAMERA_AXES = "opencv"
"""x right, y down, z forward."""

TRANSFORM_NAMING = "a_from_b"
"""``a_from_b`` maps coordinates in frame ``b`` to frame ``a``."""

DEPTH_KIND = "z"
"""Depth is the z coordinate in the camera frame, not the ray length."""

IMAGE_RANGE = (0.0, 1.0)
"""Backbone inputs are RGB in this range."""
