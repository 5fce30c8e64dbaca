"""``ColonAdapterConfig``: every weight and switch of the ColonAdapter objective, and the terms it sums by default."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple

from geoadapt.checks import check_choice, check_in_range
from geoadapt.plugins.affiliation.registration import OCCLUSION_MODES

from .terms import TermSpec, resolve_terms

__all__ = ["POSE_ALIGNMENT_STARTS", "ColonAdapterConfig"]

POSE_ALIGNMENT_STARTS = ("pose_net", "point_maps")
"""Where ``pose_alignment_start`` may begin the alignment of the backbone's pair."""


@dataclass
class ColonAdapterConfig:
    """Every weight and switch of the ColonAdapter objective; the defaults are the official values.

    Attributes:
        lambda_conf: weight of the confidence-weighted photometric loss on the centre frame (eq. 5; 0.9).
        lambda_photo: weight of the plain photometric loss on the partner frame (eq. 5; 0.1).
        lambda_photo_centre: weight of a plain photometric loss on the centre frame too. The official code adds it
            (0.1); eq. 5 of the paper has no such term (set 0 for the paper's form).
        beta: weight of ``-log C`` in the confidence-weighted loss (0.2).
        ssim_weight: alpha of the photometric error, SSIM share (0.85).
        ssim_window: ``"box"`` (official) or ``"gaussian"``.
        lambda_flow: flow term of the geometry consistency (eq. 8; 0.1).
        lambda_pose: pose term of the geometry consistency (eq. 8; 1.0).
        lambda_focal: focal consistency between the two passes (0.1).
        depth_smoothness: edge-aware smoothness of the mean-normalised depth, divided by 2^s (1e-4).
        appearance_constraint: appearance net's constraint term (0.01).
        appearance_smoothness: appearance net's smoothness term (0.01).
        flow_smoothness: flow net's edge-aware flow smoothness (1e-3).
        scales: number of scales averaged (4).
        pair_offset: offset of the partner frame the backbone pairs with the centre frame (official: +1).
        max_depth: raw backbone z above which a point is invalid (official: 150).
        min_warp_depth, max_warp_depth: range the normalised depth is clamped to for warping (official: 0, 250; a
            small positive floor avoids dividing by zero).
        occlusion: visibility from ``"splatting"`` (official), ``"forward_backward"`` or ``"both"``.
        visibility_threshold: splatted mass above which a pixel is visible (0.95).
        focal_iterations: Weiszfeld iterations of the focal estimate (10).
        known_intrinsics: warp with the batch's ground-truth ``K`` instead of the Weiszfeld focal of the point maps.
            Not the paper's setting (it knows no intrinsics): for calibrated cameras, and for measuring what the
            focal estimate costs. The focal consistency term is kept.
        pose_alignment_steps: refine the pose net's poses by direct photometric alignment before the losses use them
            (:func:`~geoadapt.plugins.affiliation.pose_alignment.align_pose_photometric`): Adam steps per level,
            coarsest first, with the current depth and intrinsics held fixed. Empty (the default, the paper's
            setting): the pose net's poses as they are. Not in the paper: a pose net from a random init learns the
            motion too slowly for short runs; ``(30, 15)`` (coarse, then fine) is what the benchmark uses.
            The pose net still gets the gradient of every loss through the refined pose.
        pose_alignment_lr: Adam's learning rate of that alignment (0.02).
        pose_alignment_start: where the alignment of the backbone's pair (centre, partner) starts: ``"pose_net"``
            (the pose net's pose, as every other pair) or ``"point_maps"`` (the pair pose of the backbone's own
            point maps, similarity Procrustes of the two passes as the pose protocol, detached): a pretrained
            backbone's pose is closer to the motion than an untrained pose net's, so the alignment refines it
            rather than finding it from near the identity.
        pose_alignment_focal: fit the focal length in that alignment too, one factor per sample (all frames of a
            snippet are one camera) from the centre frame's Weiszfeld focal, and warp with the fitted focal: a
            photometric self-calibration for backbones whose focal estimate is off in the new domain. Needs
            ``pose_alignment_steps``; not with ``known_intrinsics``.
        lambda_focal_alignment: weight of ``|log f - log f_fitted|`` between each target's Weiszfeld focal and the
            fitted one (detached), which teaches the point maps the fitted field of view (0: off).
        min_focal: floor of the focal estimate, in units of the 60-degree field-of-view focal. The official code
            has none (0), but an untrained or diverging backbone can give a focal of 0 (a singular K, NaN warps);
            0.05 (a 175-degree field of view) only guards against that.
        flow_net, appearance_net, pose_net: names in ``geoadapt.registry.NETWORKS``.
        flow_net_options, appearance_net_options, pose_net_options: their config fields.
        encoder_weights: a local ImageNet weights file for all three nets' encoders (unless their options say
            otherwise); None trains them from a random init. Never downloaded.
        terms: the main phase's terms, ``{name: {weight: w, option: value}}`` laid over the defaults that the
            weights above give (:meth:`main_terms`): an entry overrides that term's weight or options, ``None``
            (YAML ``null``) drops it, a new name adds that ``geoadapt.registry.OBJECTIVE_TERMS`` entry.
    """

    lambda_conf: float = 0.9
    lambda_photo: float = 0.1
    lambda_photo_centre: float = 0.1
    beta: float = 0.2
    ssim_weight: float = 0.85
    ssim_window: str = "box"
    lambda_flow: float = 0.1
    lambda_pose: float = 1.0
    lambda_focal: float = 0.1
    depth_smoothness: float = 1e-4
    appearance_constraint: float = 0.01
    appearance_smoothness: float = 0.01
    flow_smoothness: float = 1e-3
    scales: int = 4
    pair_offset: int = 1
    max_depth: float = 150.0
    min_warp_depth: float = 1e-3
    max_warp_depth: float = 250.0
    occlusion: str = "splatting"
    visibility_threshold: float = 0.95
    focal_iterations: int = 10
    known_intrinsics: bool = False
    pose_alignment_steps: Tuple[int, ...] = ()
    pose_alignment_lr: float = 0.02
    pose_alignment_start: str = "pose_net"
    pose_alignment_focal: bool = False
    lambda_focal_alignment: float = 0.0
    min_focal: float = 0.05
    flow_net: str = "affiliation_flow"
    appearance_net: str = "affiliation_appearance"
    pose_net: str = "affiliation_pose"
    flow_net_options: Dict[str, Any] = field(default_factory=dict)
    appearance_net_options: Dict[str, Any] = field(default_factory=dict)
    pose_net_options: Dict[str, Any] = field(default_factory=dict)
    encoder_weights: Optional[str] = None
    terms: Dict[str, Optional[Dict[str, Any]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("lambda_conf", "lambda_photo", "lambda_photo_centre", "beta", "lambda_flow", "lambda_pose",
                     "lambda_focal", "depth_smoothness", "appearance_constraint", "appearance_smoothness",
                     "flow_smoothness"):
            check_in_range(getattr(self, name), f"ColonAdapterConfig.{name}", 0.0)
        check_in_range(self.ssim_weight, "ColonAdapterConfig.ssim_weight", 0.0, 1.0)
        check_choice(self.ssim_window, "ColonAdapterConfig.ssim_window", ("box", "gaussian"))
        check_in_range(self.scales, "ColonAdapterConfig.scales", 1, 5)
        if not isinstance(self.pair_offset, int) or self.pair_offset == 0:
            raise ValueError(f"ColonAdapterConfig.pair_offset must be a non-zero integer frame offset, "
                             f"got {self.pair_offset!r}")
        check_in_range(self.max_depth, "ColonAdapterConfig.max_depth", 0.0, low_inclusive=False)
        check_in_range(self.min_warp_depth, "ColonAdapterConfig.min_warp_depth", 0.0, self.max_warp_depth,
                       low_inclusive=False)
        check_choice(self.occlusion, "ColonAdapterConfig.occlusion", OCCLUSION_MODES)
        check_in_range(self.visibility_threshold, "ColonAdapterConfig.visibility_threshold", 0.0)
        check_in_range(self.focal_iterations, "ColonAdapterConfig.focal_iterations", 0)
        check_in_range(self.min_focal, "ColonAdapterConfig.min_focal", 0.0)
        self.pose_alignment_steps = tuple(self.pose_alignment_steps)
        for index, count in enumerate(self.pose_alignment_steps):
            check_in_range(count, f"ColonAdapterConfig.pose_alignment_steps[{index}]", 0)
        check_in_range(self.pose_alignment_lr, "ColonAdapterConfig.pose_alignment_lr", 0.0, low_inclusive=False)
        check_choice(self.pose_alignment_start, "ColonAdapterConfig.pose_alignment_start", POSE_ALIGNMENT_STARTS)
        if self.pose_alignment_start != "pose_net" and not self.pose_alignment_steps:
            raise ValueError("ColonAdapterConfig.pose_alignment_start needs pose_alignment_steps (the alignment it "
                             "starts)")
        check_in_range(self.lambda_focal_alignment, "ColonAdapterConfig.lambda_focal_alignment", 0.0)
        if (self.pose_alignment_focal or self.lambda_focal_alignment) and not self.pose_alignment_steps:
            raise ValueError("ColonAdapterConfig.pose_alignment_focal and lambda_focal_alignment need "
                             "pose_alignment_steps (the alignment that fits the focal)")
        if self.pose_alignment_focal and self.known_intrinsics:
            raise ValueError("ColonAdapterConfig.pose_alignment_focal fits the focal that known_intrinsics gives; "
                             "set only one of them")
        if self.lambda_focal_alignment and not self.pose_alignment_focal:
            raise ValueError("ColonAdapterConfig.lambda_focal_alignment needs pose_alignment_focal=True")
        self.main_terms()

    def default_terms(self) -> Dict[str, Dict[str, Any]]:
        """The paper's terms with the weights of the ``lambda_*`` and smoothness fields (``focal_alignment`` only
        with ``pose_alignment_focal``)."""
        terms: Dict[str, Dict[str, Any]] = {
            "confidence_weighted": {"weight": self.lambda_conf, "beta": self.beta},
            "photometric_centre": {"weight": self.lambda_photo_centre},
            "photometric_partner": {"weight": self.lambda_photo},
            "appearance_constraint": {"weight": self.appearance_constraint},
            "appearance_smoothness": {"weight": self.appearance_smoothness},
            "depth_smoothness": {"weight": self.depth_smoothness},
            "geometry_flow": {"weight": self.lambda_flow},
            "geometry_pose": {"weight": self.lambda_pose},
            "focal_consistency": {"weight": self.lambda_focal},
        }
        if self.pose_alignment_focal:
            terms["focal_alignment"] = {"weight": self.lambda_focal_alignment}
        return terms

    def main_terms(self) -> Dict[str, TermSpec]:
        """The terms the main phase sums: :meth:`default_terms` with ``terms`` laid over them."""
        return resolve_terms(self.default_terms(), self.terms, "ColonAdapterConfig.terms")


