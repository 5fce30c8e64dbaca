"""``VGGTBackbone``: the VGGT multi-view geometry model behind geoadapt's backbone contract.

``forward(images [B, S, 3, H, W] in [0, 1]) -> GeometryOutput``:

* ``points`` = the point head's world points ``[B, S, H, W, 3]``, in the camera frame of view 0 (VGGT's world
  frame), ``conf`` their confidence; ``depth`` ``[B, S, H, W]`` (the official trailing 1 dropped) and
  ``depth_conf``;
* ``world_from_cam [B, S, 4, 4]``: the official pose encoding decodes to camera-from-world extrinsics
  ``[R | t]``; geoadapt stores camera-to-world, ``[R^T | -R^T t]`` (so view 0 is about the identity);
* ``intrinsics [B, S, 3, 3]`` in pixels of the input size (principal point at the centre);
* ``extras``: the official output dict entries ``pose_enc``, ``pose_enc_list`` and, when ``query_points`` are
  given, ``track``, ``track_list``, ``vis``, ``conf``.

:meth:`VGGTBackbone.forward_official` returns the official output dict itself (for parity checks).

With S = 2 this is the DUSt3R pair contract (both point maps in view 0's frame), so
:meth:`~geoadapt.backbone_base.GeometryBackbone.forward_both_orders` works unchanged.

Injection sites: one per aggregator block of the kinds in ``injection_after`` (default ``("global",)``: after
global block ``i``, i.e. after layer ``i``), in forward order, named ``aggregator.global_blocks.i``, width
``embed_dim``, ``block = i``; with ``injection_after=("frame", "global")`` both blocks of layer ``i`` are
sites with ``block = i``. Injectors see patch tokens only, ``[B*S, h*w, C]`` aligned with
``images.flatten(0, 1)``, one image stream (``stream = 0``). The injected tokens feed the next block and the
heads.

Memory options: ``frames_chunk_size`` (DPT heads run that many frames at a time; None = all), ``amp_dtype``
(aggregator under autocast on CUDA, ``"bfloat16"`` by default, None to disable; heads always run in float32),
:meth:`VGGTBackbone.set_gradient_checkpointing` (recompute aggregator and ViT blocks in backward).
"""

from __future__ import annotations

import contextlib
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import torch

from geoadapt.backbone_base import GeometryBackbone, InjectionSite
from geoadapt.checks import check_choice, check_images, check_shape
from geoadapt.output import GeometryOutput

from .aggregator import Aggregator
from .camera_head import CameraHead
from .config import VGGTConfig
from .dpt_head import DPTHead
from .pose_encoding import closed_form_inverse_se3, pose_encoding_to_extri_intri
from .track_head import TrackHead
from .unproject import depth_to_world_points

__all__ = ["VGGTBackbone", "MODEL_OPTIONS"]

MODEL_OPTIONS = ("frames_chunk_size", "amp_dtype", "injection_after")
"""Keyword arguments that set how the model runs, not its architecture (not part of ``model.config``)."""

_AMP_DTYPES = {"bfloat16": torch.bfloat16, "float16": torch.float16}


class VGGTBackbone(GeometryBackbone):
    """VGGT with the official module and parameter names (``aggregator``, ``camera_head``, ``point_head``,
    ``depth_head``, ``track_head``).

    Args:
        config: a :class:`~geoadapt.backbones.vggt.config.VGGTConfig`, or its nested form in part (missing
            entries take the VGGT-1B values).
        frames_chunk_size: frames per DPT-head chunk (None: all frames at once).
        amp_dtype: ``"bfloat16"``, ``"float16"`` or None: autocast dtype of the aggregator on CUDA.
        injection_after: block kinds (``"frame"``, ``"global"``) after which adapters may inject.
    """

    family = "vggt"
    multi_view = True

    def __init__(self, config: Union[VGGTConfig, Mapping[str, Any], None] = None, *,
                 frames_chunk_size: Optional[int] = 8, amp_dtype: Optional[str] = "bfloat16",
                 injection_after: Sequence[str] = ("global",)) -> None:
        super().__init__()
        self.vggt_config = VGGTConfig.from_nested(config)
        self.config = self.vggt_config.to_dict()
        if frames_chunk_size is not None and (not isinstance(frames_chunk_size, int) or frames_chunk_size < 1):
            raise ValueError(f"frames_chunk_size must be a positive int or None, got {frames_chunk_size!r}")
        if amp_dtype is not None:
            check_choice(amp_dtype, "amp_dtype", tuple(_AMP_DTYPES))
        injection_after = tuple(injection_after)
        for kind in injection_after:
            check_choice(kind, "injection_after", ("frame", "global"))
        if not injection_after:
            raise ValueError("injection_after must name at least one block kind ('frame', 'global')")
        self.frames_chunk_size = frames_chunk_size
        self.amp_dtype = amp_dtype
        self.injection_after = injection_after
        cfg = self.vggt_config
        dim_in, patch = 2 * cfg.embed_dim, cfg.patch_size
        self.aggregator = Aggregator(cfg)
        self.camera_head = CameraHead(cfg.camera_head) if cfg.enable_camera else None
        self.point_head = DPTHead.from_config(cfg.point_head, dim_in, patch) if cfg.enable_point else None
        self.depth_head = DPTHead.from_config(cfg.depth_head, dim_in, patch) if cfg.enable_depth else None
        self.track_head = TrackHead(cfg.track_head, patch) if cfg.enable_track else None
        steps = [step for step in self.aggregator.schedule() if step[0] in injection_after]
        self._sites = tuple(InjectionSite(index=n, name=f"aggregator.{kind}_blocks.{block}", dim=cfg.embed_dim,
                                          block=block) for n, (kind, block) in enumerate(steps))
        self._site_of = dict(zip(steps, self._sites))

    @property
    def patch_size(self) -> int:
        return self.vggt_config.patch_size

    def injection_sites(self) -> Tuple[InjectionSite, ...]:
        return self._sites

    def set_gradient_checkpointing(self, enabled: bool = True) -> "VGGTBackbone":
        """Recompute the aggregator's (and its ViT's) blocks in backward to save activation memory (training)."""
        self.aggregator.gradient_checkpointing = enabled
        if hasattr(self.aggregator.patch_embed, "gradient_checkpointing"):
            self.aggregator.patch_embed.gradient_checkpointing = enabled
        return self

    def _head_layers(self) -> List[int]:
        needed = []
        for head in (self.point_head, self.depth_head):
            if head is not None:
                needed += head.intermediate_layer_idx
        if self.track_head is not None:
            needed += self.track_head.feature_extractor.intermediate_layer_idx
        return needed

    def _autocast(self, images: torch.Tensor):
        if images.is_cuda and self.amp_dtype is not None:
            return torch.autocast("cuda", dtype=_AMP_DTYPES[self.amp_dtype])
        return contextlib.nullcontext()

    def forward_official(self, images: torch.Tensor, query_points: Optional[torch.Tensor] = None,
                         intermediates: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
        """The official ``VGGT.forward`` output dict.

        Args:
            images: ``[B, S, 3, H, W]`` or ``[S, 3, H, W]``, RGB in [0, 1], sides multiples of the patch size.
            query_points: ``[B, N, 2]`` or ``[N, 2]`` pixel (x, y) in frame 0, for the track head.
            intermediates: if a dict is given, it receives ``normalized_images`` (the official name), ``patch_embed.x_norm_*``,
                ``aggregated_tokens.{i}``, ``track_feature_maps`` and ``track_list.{i}``.

        Returns:
            ``pose_enc [B, S, 9]``, ``pose_enc_list``, ``depth [B, S, H, W, 1]``, ``depth_conf``,
            ``world_points [B, S, H, W, 3]``, ``world_points_conf``; with query points ``track [B, S, N, 2]``,
            ``vis``, ``conf [B, S, N]``; ``images`` in eval mode. Heads that are disabled give no entries.
        """
        if isinstance(images, torch.Tensor) and images.dim() == 4:
            images = images.unsqueeze(0)
        dims = check_images(images, "images", patch_size=self.patch_size)
        images = self.cast_images(images)
        if query_points is not None:
            if isinstance(query_points, torch.Tensor) and query_points.dim() == 2:
                query_points = query_points.unsqueeze(0)
            check_shape(query_points, "query_points", "B N 2", {"B": dims["B"]})
            if self.track_head is None:
                raise ValueError("query_points were given but this VGGT model has no track head (enable_track=False)")
        return self._predict(images, query_points, intermediates)

    def _predict(self, images: torch.Tensor, query_points: Optional[torch.Tensor],
                 intermediates: Optional[Dict[str, Any]]) -> Dict[str, Any]:
        """:meth:`forward_official` on checked, batched inputs (also usable on the meta device, e.g. to count FLOPs:
        meta tensors have no values to check)."""
        inject = None
        if self._injector_names:
            encoded = self.encode_for_injection(images.flatten(0, 1))

            def inject(kind: str, block: int, patches: torch.Tensor) -> torch.Tensor:
                return self.inject(self._site_of[(kind, block)], patches, encoded, 0)

        with self._autocast(images):
            layers, patch_start_idx = self.aggregator(images, inject, self.injection_after, self._head_layers(),
                                                      intermediates)
        # Autocast leaves the tokens in half precision; the heads take float32 (a float64 model stays float64).
        layers = [layer.float() if layer is not None and layer.dtype in (torch.float16, torch.bfloat16) else layer
                  for layer in layers]
        if intermediates is not None:
            intermediates.update({f"aggregated_tokens.{i}": layer for i, layer in enumerate(layers)
                                  if layer is not None})
        predictions: Dict[str, Any] = {}
        # The heads run in float32 even when the caller or amp_dtype autocasts (as upstream).
        no_autocast = (torch.autocast(images.device.type, enabled=False) if images.device.type in ("cpu", "cuda")
                       else contextlib.nullcontext())
        with no_autocast:
            if self.camera_head is not None:
                pose_enc_list = self.camera_head(layers)
                predictions["pose_enc"] = pose_enc_list[-1]
                predictions["pose_enc_list"] = pose_enc_list
            if self.depth_head is not None:
                depth, depth_conf = self.depth_head(layers, images, patch_start_idx, self.frames_chunk_size)
                predictions["depth"], predictions["depth_conf"] = depth, depth_conf
            if self.point_head is not None:
                points, points_conf = self.point_head(layers, images, patch_start_idx, self.frames_chunk_size)
                predictions["world_points"], predictions["world_points_conf"] = points, points_conf
            if query_points is not None:
                tracks, vis, conf, feature_maps = self.track_head(layers, images, patch_start_idx,
                                                                  query_points.float(),
                                                                  frames_chunk_size=self.frames_chunk_size)
                predictions.update(track=tracks[-1], track_list=tracks, vis=vis, conf=conf)
                if intermediates is not None:
                    intermediates["track_feature_maps"] = feature_maps
                    intermediates.update({f"track_list.{i}": t for i, t in enumerate(tracks)})
        if not self.training:
            predictions["images"] = images
        return predictions

    def forward(self, images: torch.Tensor, query_points: Optional[torch.Tensor] = None) -> GeometryOutput:
        """``images [B, S, 3, H, W]`` in [0, 1] -> :class:`GeometryOutput` (see the module docstring)."""
        predictions = self.forward_official(images, query_points)
        height, width = predictions["images"].shape[-2:] if "images" in predictions else images.shape[-2:]
        world_from_cam = intrinsics = None
        if "pose_enc" in predictions:
            cam_from_world, intrinsics = pose_encoding_to_extri_intri(predictions["pose_enc"], (height, width))
            world_from_cam = closed_form_inverse_se3(cam_from_world)
        depth = predictions["depth"][..., 0] if "depth" in predictions else None
        depth_conf = predictions.get("depth_conf")
        if "world_points" in predictions:
            points, conf = predictions["world_points"], predictions["world_points_conf"]
        else:  # no point head: unproject the depth with the predicted cameras (config guarantees both exist)
            points = depth_to_world_points(depth, cam_from_world, intrinsics)[0]
            conf = depth_conf
        extras = {key: value for key, value in predictions.items()
                  if key not in ("depth", "depth_conf", "world_points", "world_points_conf", "images")}
        return GeometryOutput(points=points, conf=conf, depth=depth, depth_conf=depth_conf,
                              world_from_cam=world_from_cam, intrinsics=intrinsics, extras=extras)
