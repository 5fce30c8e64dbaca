"""``ColonAdapterObjective``: the self-supervised objective of ColonAdapter (RA-L 2025), faults of the official
code fixed. The mapping of every term to the paper and to the official weights is in ``docs/objective.md``.

Frames: a snippet ``images [B, T, 3, H, W]`` with ``offsets`` (default (-1, 0, 1)). The backbone sees the pair
(centre, partner) = (offset 0, offset ``pair_offset``), in both orders. Two target frames are reconstructed from
every other frame of the snippet: the **centre** frame with the confidence-weighted photometric loss (its
confidence C^{t;t} from the forward pass) plus, with ``lambda_photo_centre``, the plain one; the **partner** frame
with the plain photometric loss only (the paper's "frame t-1" term). Each target group is counted once.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Dict, List, Optional, Tuple

import torch
from torch import nn

from geoadapt.checks import check_choice, check_images, check_in_range, check_shape
from geoadapt.output import GeometryOutput
from geoadapt.geometry import estimate_focal, intrinsics_from_focal, inverse_warp, rigid_flow, se3_inverse
from geoadapt.plugins.affiliation.pose_alignment import align_pose_photometric
from geoadapt.plugins.affiliation.registration import OCCLUSION_MODES, Registration, register
from geoadapt.registry import LOSSES, NETWORKS

from .common import Terms, masked_mean
from .focal import focal_consistency_loss
from .geometry import geometry_consistency_loss, shared_scale_normalisation, valid_points
from .photometric import confidence_weighted_loss, photometric_error
from .registration import appearance_loss, flow_registration_loss
from .smoothness import depth_smoothness_loss

__all__ = ["ColonAdapterConfig", "ColonAdapterObjective", "snippet_frames", "build_network", "GEOMETRY_FLOWS"]

GEOMETRY_FLOWS = ("flow_net", "rigid")
"""Where the geometry consistency's flow term takes its flows and masks from: the flow net (the paper), or the
rigid flow of the target's own depth, the warps' intrinsics and the (aligned) pose."""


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
        geometry_flow: one of :data:`GEOMETRY_FLOWS`. ``"flow_net"`` (the paper): the flow term resamples through
            the flow net's flows, masked by its occlusion masks. ``"rigid"`` (not the paper's): through the flow
            that each target's own depth, the intrinsics of the warps and the pose (the aligned one with
            ``pose_alignment_steps``) induce, detached, valid where it lands inside the other frame. A flow net
            that has not learned the motion yet gives nearly zero flow, and the flow term then pulls the
            cross-view point maps towards zero motion, which the rigid flow avoids.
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
    """

    lambda_conf: float = 0.9
    lambda_photo: float = 0.1
    lambda_photo_centre: float = 0.1
    beta: float = 0.2
    ssim_weight: float = 0.85
    ssim_window: str = "box"
    lambda_flow: float = 0.1
    lambda_pose: float = 1.0
    geometry_flow: str = "flow_net"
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

    def __post_init__(self) -> None:
        for name in ("lambda_conf", "lambda_photo", "lambda_photo_centre", "beta", "lambda_flow", "lambda_pose",
                     "lambda_focal", "depth_smoothness", "appearance_constraint", "appearance_smoothness",
                     "flow_smoothness"):
            check_in_range(getattr(self, name), f"ColonAdapterConfig.{name}", 0.0)
        check_in_range(self.ssim_weight, "ColonAdapterConfig.ssim_weight", 0.0, 1.0)
        check_choice(self.ssim_window, "ColonAdapterConfig.ssim_window", ("box", "gaussian"))
        check_choice(self.geometry_flow, "ColonAdapterConfig.geometry_flow", GEOMETRY_FLOWS)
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
        check_in_range(self.lambda_focal_alignment, "ColonAdapterConfig.lambda_focal_alignment", 0.0)
        if (self.pose_alignment_focal or self.lambda_focal_alignment) and not self.pose_alignment_steps:
            raise ValueError("ColonAdapterConfig.pose_alignment_focal and lambda_focal_alignment need "
                             "pose_alignment_steps (the alignment that fits the focal)")
        if self.pose_alignment_focal and self.known_intrinsics:
            raise ValueError("ColonAdapterConfig.pose_alignment_focal fits the focal that known_intrinsics gives; "
                             "set only one of them")
        if self.lambda_focal_alignment and not self.pose_alignment_focal:
            raise ValueError("ColonAdapterConfig.lambda_focal_alignment needs pose_alignment_focal=True")


def build_network(name: str, options: Dict[str, Any], encoder_weights: Optional[str] = None) -> nn.Module:
    """Build ``NETWORKS[name]`` from its config class and ``options`` (``encoder_weights`` fills the encoder's)."""
    network_class = NETWORKS.get(name)
    options = dict(options)
    config_class = getattr(network_class, "config_class", None)
    if config_class is None:
        return network_class(**options)
    if encoder_weights is not None and "encoder" in {f.name for f in fields(config_class)}:
        encoder = dict(options.get("encoder", {}))
        encoder.setdefault("pretrained", encoder_weights)
        options["encoder"] = encoder
    return network_class(config_class(**options))


def snippet_frames(batch: Dict[str, Any], pair_offset: int) -> Tuple[List[torch.Tensor], List[int], int, int]:
    """Split a batch into frames: ``(frames [B, 3, H, W] each, offsets, centre index, partner index)``."""
    if "images" not in batch:
        raise KeyError(f"the batch must hold 'images' [B, T, 3, H, W]; it has keys {sorted(batch)}")
    images = batch["images"]
    dims = check_images(images, "batch['images']", min_views=2)
    offsets = batch.get("offsets")
    if offsets is None:
        if dims["S"] != 3:
            raise ValueError(f"batch['offsets'] is missing and batch['images'] holds {dims['S']} frames; the default "
                             "offsets (-1, 0, 1) need exactly 3")
        offsets = [-1, 0, 1]
    else:
        offsets = torch.as_tensor(offsets)
        if offsets.dim() == 2:  # collated: one row per sample, which must agree
            if not bool((offsets == offsets[:1]).all()):
                raise ValueError("batch['offsets'] differs between the samples of the batch; every sample of one "
                                 "batch must have the same frame offsets")
            offsets = offsets[0]
        offsets = [int(o) for o in offsets.tolist()]
    if len(offsets) != dims["S"] or len(set(offsets)) != len(offsets):
        raise ValueError(f"batch['offsets'] must give {dims['S']} distinct offsets, one per frame, got {offsets}")
    for wanted, role in ((0, "centre"), (pair_offset, "partner (pair_offset)")):
        if wanted not in offsets:
            raise ValueError(f"the {role} frame at offset {wanted} is not in the batch's offsets {offsets}")
    return list(images.unbind(1)), offsets, offsets.index(0), offsets.index(pair_offset)


@LOSSES.register("colonadapter")
class ColonAdapterObjective(nn.Module):
    """ColonAdapter's objective: two phases per step, ``"flow"`` (flow net) then ``"main"`` (backbone adapters,
    appearance and pose nets).

    Args:
        config: a :class:`ColonAdapterConfig`; or give its fields as keyword arguments (what a recipe does).
        flow_net, appearance_net, pose_net: ready modules to use instead of building the configured ones (a
            user's own nets; interfaces in :mod:`geoadapt.plugins.affiliation.networks`).

    ``forward(batch, model, phase) -> (loss, terms)``; the model is a :class:`~geoadapt.GeometryBackbone` (not used
    by the ``"flow"`` phase). The objective owns the affiliation nets: move it to the model's device and save its
    ``state_dict`` with the checkpoint.
    """

    phases = ("flow", "main")

    def __init__(self, config: Optional[ColonAdapterConfig] = None, *, flow_net: Optional[nn.Module] = None,
                 appearance_net: Optional[nn.Module] = None, pose_net: Optional[nn.Module] = None,
                 **options: Any) -> None:
        super().__init__()
        if config is not None and options:
            raise TypeError("give either a ColonAdapterConfig or its fields as keyword arguments, not both")
        self.config = config if config is not None else ColonAdapterConfig(**options)
        cfg = self.config
        self.flow_net = flow_net if flow_net is not None else build_network(
            cfg.flow_net, cfg.flow_net_options, cfg.encoder_weights)
        self.appearance_net = appearance_net if appearance_net is not None else build_network(
            cfg.appearance_net, cfg.appearance_net_options, cfg.encoder_weights)
        self.pose_net = pose_net if pose_net is not None else build_network(
            cfg.pose_net, cfg.pose_net_options, cfg.encoder_weights)

    def parameter_groups(self, model: nn.Module) -> Dict[str, List[nn.Parameter]]:
        """``{"flow": flow net, "main": the model's trainable parameters + appearance and pose nets}``."""
        main = [p for p in model.parameters() if p.requires_grad]
        main += list(self.appearance_net.parameters()) + list(self.pose_net.parameters())
        return {"flow": list(self.flow_net.parameters()), "main": main}

    def forward(self, batch: Dict[str, Any], model: Optional[nn.Module], phase: str) -> Tuple[torch.Tensor, Terms]:
        check_choice(phase, "phase", self.phases)
        frames, offsets, centre, partner = snippet_frames(batch, self.config.pair_offset)
        pairs = [(target, source) for target in (centre, partner) for source in range(len(frames)) if source != target]
        if phase == "flow":
            return self._flow_phase(frames, pairs)
        if model is None:
            raise ValueError("the 'main' phase needs the backbone model")
        known_K = None
        if self.config.known_intrinsics:
            if "K" not in batch:
                raise KeyError(f"known_intrinsics=True needs batch['K'] [B, T, 3, 3]; the batch has {sorted(batch)}")
            known_K = batch["K"]
            check_shape(known_K, "batch['K']", f"B {len(frames)} 3 3")
        return self._main_phase(frames, offsets, centre, partner, pairs, model, known_K)

    # -- pieces ---------------------------------------------------------------------------------------------------

    def _register(self, frames: List[torch.Tensor], pairs: List[Tuple[int, int]]) -> Dict[Tuple[int, int],
                                                                                          Registration]:
        """Register every (target, source) pair, all pairs in one batched flow-net call."""
        sources = torch.cat([frames[source] for _, source in pairs])
        targets = torch.cat([frames[target] for target, _ in pairs])
        stacked = register(self.flow_net, sources, targets, scales=self.config.scales,
                           occlusion=self.config.occlusion, threshold=self.config.visibility_threshold)
        return dict(zip(pairs, stacked.split(frames[0].shape[0])))

    def _calibrate(self, registrations: Dict[Tuple[int, int], Registration], frames: List[torch.Tensor]
                   ) -> Tuple[Dict[Tuple[int, int], List[torch.Tensor]], Dict[Tuple[int, int], List[torch.Tensor]]]:
        """Per pair and scale, the brightness-calibrated target clamp(target + appearance * visible, 0, 1) and the
        appearance change; the appearance net runs once over all pairs."""
        pairs = list(registrations)
        registered = torch.cat([registrations[pair].registered[0].detach() for pair in pairs])
        targets = torch.cat([frames[target] for target, _ in pairs])
        outputs = [output.float() for output in self.appearance_net(registered, targets)]
        outputs = [outputs[min(s, len(outputs) - 1)].split(frames[0].shape[0]) for s in range(self.config.scales)]
        calibrated, changes = {}, {}
        for index, (target, source) in enumerate(pairs):
            visible = registrations[(target, source)].visible[0].unsqueeze(1)
            changes[(target, source)] = [per_scale[index] for per_scale in outputs]
            calibrated[(target, source)] = [(frames[target] + change * visible).clamp(0.0, 1.0)
                                            for change in changes[(target, source)]]
        return calibrated, changes

    def _flow_phase(self, frames: List[torch.Tensor], pairs: List[Tuple[int, int]]) -> Tuple[torch.Tensor, Terms]:
        cfg = self.config
        losses, terms = [], _TermMeans()
        registrations = self._register(frames, pairs)
        with torch.no_grad():
            calibrated, _ = self._calibrate(registrations, frames)
        with _full_precision(frames[0]):
            for pair in pairs:
                registration = registrations[pair]
                for scale in range(cfg.scales):
                    loss, named = flow_registration_loss(
                        registration.registered[scale], calibrated[pair][scale], registration.visible[scale],
                        registration.flows[scale], scale=scale, flow_smoothness=cfg.flow_smoothness)
                    losses.append(loss)
                    terms.add(named)
            loss = torch.stack(losses).mean()
        return loss, {**terms.means(), "total": loss.detach()}

    def _main_phase(self, frames: List[torch.Tensor], offsets: List[int], centre: int, partner: int,
                    pairs: List[Tuple[int, int]], model: nn.Module,
                    known_K: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, Terms]:
        with torch.no_grad():  # the flow net is trained by its own phase only
            registrations = self._register(frames, pairs)

        forward, reverse = model.forward_both_orders(torch.stack([frames[centre], frames[partner]], dim=1))
        # The pose net sees each pair of frames in time order, all pairs in one batch; the opposite direction is
        # the exact inverse.
        ordered = sorted({tuple(sorted(pair, key=offsets.__getitem__)) for pair in pairs})
        later_from_earlier = self.pose_net(torch.cat([frames[earlier] for earlier, _ in ordered]),
                                           torch.cat([frames[later] for _, later in ordered])).float()
        poses = dict(zip(ordered, later_from_earlier.split(frames[0].shape[0])))
        calibrated, changes = self._calibrate(registrations, frames)
        with _full_precision(frames[0]):
            return self._main_losses(frames, offsets, centre, partner, pairs, forward, reverse, poses,
                                     registrations, calibrated, changes, known_K)

    def _main_losses(self, frames: List[torch.Tensor], offsets: List[int], centre: int, partner: int,
                     pairs: List[Tuple[int, int]], forward: GeometryOutput, reverse: GeometryOutput,
                     poses: Dict[Tuple[int, int], torch.Tensor], registrations: Dict[Tuple[int, int], Registration],
                     calibrated: Dict[Tuple[int, int], List[torch.Tensor]],
                     changes: Dict[Tuple[int, int], List[torch.Tensor]],
                     known_K: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, Terms]:
        cfg = self.config
        height, width = frames[0].shape[-2:]
        forward_valid = valid_points(forward.points, cfg.max_depth)
        reverse_valid = valid_points(reverse.points, cfg.max_depth)
        forward_points, reverse_points, _ = shared_scale_normalisation(
            forward.points.float(), reverse.points.float(), forward_valid)
        own_points = {centre: forward_points[:, 0], partner: reverse_points[:, 0]}
        own_valid = {centre: forward_valid[:, 0], partner: reverse_valid[:, 0]}
        depth = {t: torch.nan_to_num(own_points[t][..., 2], nan=cfg.max_warp_depth).clamp(
            cfg.min_warp_depth, cfg.max_warp_depth) for t in own_points}
        focal = {t: estimate_focal(own_points[t], iters=cfg.focal_iterations, min_focal=cfg.min_focal)
                 for t in own_points}
        intrinsics = {t: known_K[:, t].float() if known_K is not None else intrinsics_from_focal(focal[t], height, width)
                      for t in own_points}
        focal_alignment = None
        if cfg.pose_alignment_steps:
            poses, fitted_K = self._align_poses(frames, centre, poses, depth, intrinsics, own_valid)
            if fitted_K is not None:
                fitted_focal = fitted_K[:, 0, 0]
                focal_alignment = torch.stack([(focal[t].log() - fitted_focal.log()).abs() for t in focal]).mean()
                intrinsics = {t: fitted_K for t in intrinsics}
        conf = forward.conf[:, 0].float()
        confidence = torch.where(forward_valid[:, 0], conf, torch.ones_like(conf))

        def source_from_target(target: int, source: int) -> torch.Tensor:
            earlier, later = sorted((target, source), key=offsets.__getitem__)
            return poses[(earlier, later)] if target == earlier else se3_inverse(poses[(earlier, later)])

        reconstructions, masks = {}, {}
        for target, source in pairs:
            warped, inside = inverse_warp(frames[source].float(), depth[target], intrinsics[target],
                                          source_from_target(target, source))
            reconstructions[(target, source)] = warped
            masks[(target, source)] = inside & own_valid[target] & registrations[(target, source)].visible[0].bool()

        terms = _TermMeans()
        per_scale = []
        for scale in range(cfg.scales):
            group: Dict[str, List[torch.Tensor]] = {"conf": [], "centre": [], "partner": [], "appearance": []}
            for target, source in pairs:
                pair = (target, source)
                error = photometric_error(reconstructions[pair], calibrated[pair][scale], alpha=cfg.ssim_weight,
                                          window=cfg.ssim_window)
                plain = masked_mean(error, masks[pair])
                if target == centre:
                    conf_loss, named = confidence_weighted_loss(error, confidence, masks[pair], beta=cfg.beta)
                    group["conf"].append(conf_loss)
                    group["centre"].append(plain)
                    terms.add(named)
                else:
                    group["partner"].append(plain)
                registration = registrations[pair]
                appearance, named = appearance_loss(
                    calibrated[pair][scale], registration.registered[0], changes[pair][scale], frames[target],
                    registration.visible[0], appearance_constraint=cfg.appearance_constraint,
                    appearance_smoothness_weight=cfg.appearance_smoothness)
                group["appearance"].append(appearance)
                terms.add(named)
            smooth = torch.stack([depth_smoothness_loss(depth[t], frames[t], scale=scale)[0] for t in depth]).mean()
            means = {name: torch.stack(values).mean() for name, values in group.items()}
            terms.add({"photometric_centre": means["centre"].detach(), "photometric_partner": means["partner"].detach(),
                       "depth_smoothness": smooth.detach()})
            per_scale.append(cfg.lambda_conf * means["conf"] + cfg.lambda_photo_centre * means["centre"]
                             + cfg.lambda_photo * means["partner"] + means["appearance"]
                             + cfg.depth_smoothness * smooth)
        multiscale = torch.stack(per_scale).mean()

        partner_from_centre = source_from_target(centre, partner)
        if cfg.geometry_flow == "rigid":
            into_centre = rigid_flow(depth[partner].detach(), intrinsics[partner].detach(),
                                     se3_inverse(partner_from_centre).detach())
            into_partner = rigid_flow(depth[centre].detach(), intrinsics[centre].detach(),
                                      partner_from_centre.detach())
        else:  # on the partner's grid pointing into the centre frame, and the other way round
            into_centre = (registrations[(partner, centre)].flows[0], registrations[(partner, centre)].visible[0])
            into_partner = (registrations[(centre, partner)].flows[0], registrations[(centre, partner)].visible[0])
        geometry, geometry_terms = geometry_consistency_loss(
            forward_points, reverse_points, *into_centre, *into_partner,
            partner_from_centre, se3_inverse(partner_from_centre),
            forward_valid=forward_valid, reverse_valid=reverse_valid,
            lambda_flow=cfg.lambda_flow, lambda_pose=cfg.lambda_pose)
        focal_loss, focal_terms = focal_consistency_loss(focal[centre], focal[partner])
        loss = multiscale + geometry + cfg.lambda_focal * focal_loss
        if focal_alignment is not None:
            loss = loss + cfg.lambda_focal_alignment * focal_alignment
            focal_terms = {**focal_terms, "focal_alignment": focal_alignment.detach(),
                           "focal_fitted": intrinsics[centre][:, 0, 0].mean()}
        return loss, {**terms.means(), **geometry_terms, **focal_terms, "focal_centre": focal[centre].mean().detach(),
                      "multiscale": multiscale.detach(), "total": loss.detach()}

    def _align_poses(self, frames: List[torch.Tensor], centre: int, poses: Dict[Tuple[int, int], torch.Tensor],
                     depth: Dict[int, torch.Tensor], intrinsics: Dict[int, torch.Tensor],
                     valid: Dict[int, torch.Tensor]
                     ) -> Tuple[Dict[Tuple[int, int], torch.Tensor], Optional[torch.Tensor]]:
        """Each ``later_from_earlier`` refined by photometric alignment (one batched fit for all pairs), warping
        from the frame of the pair that has a depth map (the earlier one where both have). The refined value
        keeps the pose net's gradient: ``correction.detach() @ pose``. Also the fitted intrinsics ``[B, 3, 3]``
        with ``pose_alignment_focal`` (one camera per sample, starting from the centre's), else None."""
        cfg = self.config
        problems = []  # (pair, target, source, source_from_target)
        for (earlier, later), pose in poses.items():
            if earlier in depth:
                problems.append(((earlier, later), earlier, later, pose))
            else:
                problems.append(((earlier, later), later, earlier, se3_inverse(pose)))
        batch = frames[0].shape[0]
        start_K = [intrinsics[centre] if cfg.pose_alignment_focal else intrinsics[target]
                   for _, target, _, _ in problems]
        fitted = align_pose_photometric(
            torch.cat([frames[target] for _, target, _, _ in problems]).float(),
            torch.cat([frames[source] for _, _, source, _ in problems]).float(),
            torch.cat([depth[target] for _, target, _, _ in problems]),
            torch.cat(start_K).detach(),
            torch.cat([pose for _, _, _, pose in problems]),
            steps=cfg.pose_alignment_steps, lr=cfg.pose_alignment_lr,
            mask=torch.cat([valid[target] for _, target, _, _ in problems]),
            focal_groups=torch.arange(batch).repeat(len(problems)) if cfg.pose_alignment_focal else None)
        aligned = {}
        for (pair, target, _, pose), refined in zip(problems, fitted.source_from_target.split(batch)):
            correction = refined @ se3_inverse(pose.detach())
            refined_with_grad = correction @ pose
            aligned[pair] = refined_with_grad if target == pair[0] else se3_inverse(refined_with_grad)
        return aligned, fitted.K[:batch] if cfg.pose_alignment_focal else None


def _full_precision(like: torch.Tensor):
    """Autocast off on ``like``'s device: warps, focal estimates and pyramids need float32 precision."""
    return torch.autocast(device_type=like.device.type, enabled=False)


class _TermMeans:
    """Collects named scalar terms over pairs and scales and reports their means."""

    def __init__(self) -> None:
        self._values: Dict[str, List[torch.Tensor]] = {}

    def add(self, terms: Terms) -> None:
        for name, value in terms.items():
            self._values.setdefault(name, []).append(value)

    def means(self) -> Terms:
        return {name: torch.stack(values).mean() for name, values in self._values.items()}
