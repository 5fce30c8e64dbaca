"""The pair-geometry step of the ColonAdapter objective: from a snippet and what the backbone and the affiliation nets
predicted for it, everything its terms read (point maps, depth, focal, intrinsics, poses, flows, masks, calibrated
targets, photometric errors) as one :class:`PairGeometry`.

Frames: a snippet ``images [B, T, 3, H, W]`` with ``offsets`` (default (-1, 0, 1)). The backbone sees the pair
(centre, partner) = (offset 0, offset ``pair_offset``), in both orders. Two target frames, the centre and the
partner, are reconstructed from every other frame of the snippet.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import torch

from geoadapt.checks import check_images
from geoadapt.geometry import estimate_focal, intrinsics_from_focal, inverse_warp, se3_inverse
from geoadapt.output import GeometryOutput
from geoadapt.predict.pair_pose import relative_pose_from_pair
from geoadapt.plugins.affiliation.pose_alignment import align_pose_photometric
from geoadapt.plugins.affiliation.registration import Registration
from geoadapt.plugins.losses.geometry import shared_scale_normalisation, valid_points
from geoadapt.plugins.losses.photometric import photometric_error

from .colonadapter_config import ColonAdapterConfig

__all__ = ["Snippet", "snippet_frames", "Predictions", "PairGeometry", "pair_geometry", "align_poses"]

Pair = Tuple[int, int]
"""``(target, source)`` frame indices of a reconstruction, or ``(earlier, later)`` of a pose."""


@dataclass
class Snippet:
    """The frames of a batch and which of them the backbone pairs: ``frames[i]`` is ``[B, 3, H, W]`` at
    ``offsets[i]``; ``centre`` and ``partner`` index the frames at offsets 0 and ``pair_offset``."""

    frames: List[torch.Tensor]
    offsets: List[int]
    centre: int
    partner: int

    @property
    def pairs(self) -> List[Pair]:
        """Every ``(target, source)`` reconstruction: each of the two targets from every other frame."""
        return [(target, source) for target in (self.centre, self.partner)
                for source in range(len(self.frames)) if source != target]


def _offsets(batch: Dict[str, Any], frames: int) -> List[int]:
    """The batch's frame offsets (one row for a collated ``[B, T]``, which must agree), default (-1, 0, 1)."""
    offsets = batch.get("offsets")
    if offsets is None:
        if frames != 3:
            raise ValueError(f"batch['offsets'] is missing and batch['images'] holds {frames} frames; the default "
                             "offsets (-1, 0, 1) need exactly 3")
        return [-1, 0, 1]
    offsets = torch.as_tensor(offsets)
    if offsets.dim() == 2:  # collated: one row per sample, which must agree
        if not bool((offsets == offsets[:1]).all()):
            raise ValueError("batch['offsets'] differs between the samples of the batch; every sample of one "
                             "batch must have the same frame offsets")
        offsets = offsets[0]
    return [int(o) for o in offsets.tolist()]


def snippet_frames(batch: Dict[str, Any], pair_offset: int) -> Snippet:
    """Split a batch into its frames; raises naming the key when images or offsets do not fit."""
    if "images" not in batch:
        raise KeyError(f"the batch must hold 'images' [B, T, 3, H, W]; it has keys {sorted(batch)}")
    images = batch["images"]
    dims = check_images(images, "batch['images']", min_views=2)
    offsets = _offsets(batch, dims["S"])
    if len(offsets) != dims["S"] or len(set(offsets)) != len(offsets):
        raise ValueError(f"batch['offsets'] must give {dims['S']} distinct offsets, one per frame, got {offsets}")
    for wanted, role in ((0, "centre"), (pair_offset, "partner (pair_offset)")):
        if wanted not in offsets:
            raise ValueError(f"the {role} frame at offset {wanted} is not in the batch's offsets {offsets}")
    return Snippet(list(images.unbind(1)), offsets, offsets.index(0), offsets.index(pair_offset))


@dataclass
class Predictions:
    """What the nets gave for a snippet: the backbone's two passes over (centre, partner), the pose net's
    ``later_from_earlier`` per time-ordered pair, the flow net's registration and the appearance net's change and
    calibrated target (per scale) per ``(target, source)``."""

    forward: GeometryOutput
    reverse: GeometryOutput
    later_from_earlier: Dict[Pair, torch.Tensor]
    registrations: Dict[Pair, Registration]
    calibrated: Dict[Pair, List[torch.Tensor]]
    appearance_changes: Dict[Pair, List[torch.Tensor]]


@dataclass
class PairGeometry:
    """What the terms of the main phase read, for one snippet.

    Attributes:
        forward_points, reverse_points: ``[B, 2, H, W, 3]`` X^(c;c), X^(p;c) and X^(p;p), X^(c;p), divided by the
            forward pass's mean distance; forward_valid, reverse_valid: ``[B, 2, H, W]`` their valid points.
        depth, focal, intrinsics: per target frame, the warping depth ``[B, H, W]`` (clamped), the Weiszfeld focal
            ``[B]`` of its own point map and the intrinsics ``[B, 3, 3]`` the warps use.
        confidence: ``[B, H, W]`` C^(c;c), 1 where the point is invalid.
        source_from_target: ``[B, 4, 4]`` per ``(target, source)``, the pose net's (or aligned) pose.
        masks: ``[B, H, W]`` per ``(target, source)``: inside the source, a valid point and visible.
        errors: per ``(target, source)`` and scale, the photometric error ``[B, H, W]`` of the reconstruction
            against the calibrated target.
        fitted_focal: ``[B]`` the focal the pose alignment fitted (``pose_alignment_focal``), else None.
    """

    snippet: Snippet
    predictions: Predictions
    scales: int
    forward_points: torch.Tensor
    reverse_points: torch.Tensor
    forward_valid: torch.Tensor
    reverse_valid: torch.Tensor
    depth: Dict[int, torch.Tensor]
    focal: Dict[int, torch.Tensor]
    intrinsics: Dict[int, torch.Tensor]
    confidence: torch.Tensor
    source_from_target: Dict[Pair, torch.Tensor]
    masks: Dict[Pair, torch.Tensor]
    errors: Dict[Pair, List[torch.Tensor]]
    fitted_focal: Optional[torch.Tensor]


def _source_from_target(poses: Dict[Pair, torch.Tensor], offsets: List[int], target: int, source: int
                        ) -> torch.Tensor:
    earlier, later = sorted((target, source), key=offsets.__getitem__)
    return poses[(earlier, later)] if target == earlier else se3_inverse(poses[(earlier, later)])


def pair_geometry(snippet: Snippet, predictions: Predictions, config: ColonAdapterConfig,
                  known_K: Optional[torch.Tensor] = None) -> PairGeometry:
    """The pair-geometry step: normalised point maps, depth, focal and intrinsics of both targets, the (aligned)
    poses, every reconstruction's mask and photometric error. Run with autocast off."""
    cfg, frames, centre, partner = config, snippet.frames, snippet.centre, snippet.partner
    forward, reverse = predictions.forward, predictions.reverse
    height, width = frames[0].shape[-2:]
    forward_valid = valid_points(forward.points, cfg.max_depth)
    reverse_valid = valid_points(reverse.points, cfg.max_depth)
    forward_points, reverse_points, distance = shared_scale_normalisation(
        forward.points.float(), reverse.points.float(), forward_valid)
    own_points = {centre: forward_points[:, 0], partner: reverse_points[:, 0]}
    own_valid = {centre: forward_valid[:, 0], partner: reverse_valid[:, 0]}
    depth = {t: torch.nan_to_num(own_points[t][..., 2], nan=cfg.max_warp_depth).clamp(
        cfg.min_warp_depth, cfg.max_warp_depth) for t in own_points}
    focal = {t: estimate_focal(own_points[t], iters=cfg.focal_iterations, min_focal=cfg.min_focal)
             for t in own_points}
    intrinsics = {t: known_K[:, t].float() if known_K is not None else intrinsics_from_focal(focal[t], height, width)
                  for t in own_points}
    poses, fitted_focal = predictions.later_from_earlier, None
    if cfg.pose_alignment_steps:
        starts = ({**poses, **point_map_start(snippet, forward, reverse, distance)}
                  if cfg.pose_alignment_start == "point_maps" else poses)
        poses, fitted_K = align_poses(snippet, poses, depth, intrinsics, own_valid, cfg, starts)
        if fitted_K is not None:
            fitted_focal = fitted_K[:, 0, 0]
            intrinsics = {t: fitted_K for t in intrinsics}
    conf = forward.conf[:, 0].float()
    source_from_target = {(t, s): _source_from_target(poses, snippet.offsets, t, s) for t, s in snippet.pairs}
    masks, errors = {}, {}
    for target, source in snippet.pairs:
        pair = (target, source)
        warped, inside = inverse_warp(frames[source].float(), depth[target], intrinsics[target],
                                      source_from_target[pair])
        masks[pair] = inside & own_valid[target] & predictions.registrations[pair].visible[0].bool()
        errors[pair] = [photometric_error(warped, calibrated, alpha=cfg.ssim_weight, window=cfg.ssim_window)
                        for calibrated in predictions.calibrated[pair]]
    return PairGeometry(
        snippet=snippet, predictions=predictions, scales=cfg.scales, forward_points=forward_points,
        reverse_points=reverse_points, forward_valid=forward_valid, reverse_valid=reverse_valid, depth=depth,
        focal=focal, intrinsics=intrinsics, confidence=torch.where(forward_valid[:, 0], conf, torch.ones_like(conf)),
        source_from_target=source_from_target, masks=masks, errors=errors, fitted_focal=fitted_focal)


def point_map_start(snippet: Snippet, forward: GeometryOutput, reverse: GeometryOutput, distance: torch.Tensor
                    ) -> Dict[Pair, torch.Tensor]:
    """``{(earlier, later): later_from_earlier [B, 4, 4]}`` of the backbone's pair from its own point maps
    (similarity Procrustes of the two passes, as the pose protocol), detached, the translation divided by the
    forward pass's mean ``distance [B]`` as the warping depth is."""
    def full_precision(output: GeometryOutput) -> GeometryOutput:
        return GeometryOutput(points=output.points.detach().float(), conf=output.conf.detach().float())

    partner_from_centre, _ = relative_pose_from_pair(full_precision(forward), full_precision(reverse))
    partner_from_centre[:, :3, 3] /= distance.detach().float()[:, None]
    centre, partner = snippet.centre, snippet.partner
    if snippet.offsets[centre] < snippet.offsets[partner]:
        return {(centre, partner): partner_from_centre}
    return {(partner, centre): se3_inverse(partner_from_centre)}


def align_poses(snippet: Snippet, poses: Dict[Pair, torch.Tensor], depth: Dict[int, torch.Tensor],
                intrinsics: Dict[int, torch.Tensor], valid: Dict[int, torch.Tensor], config: ColonAdapterConfig,
                starts: Dict[Pair, torch.Tensor]) -> Tuple[Dict[Pair, torch.Tensor], Optional[torch.Tensor]]:
    """Each ``later_from_earlier`` of ``poses`` refined by photometric alignment (one batched fit for all pairs)
    from its value in ``starts`` (``poses`` itself, or other values for some pairs), warping from the frame of the
    pair that has a depth map (the earlier one where both have). The refined value keeps the pose net's gradient:
    ``correction.detach() @ pose``. Also the fitted intrinsics ``[B, 3, 3]`` with ``pose_alignment_focal`` (one
    camera per sample, starting from the centre's), else None."""
    cfg, frames = config, snippet.frames
    problems = []  # (pair, target, source, pose, starting source_from_target)
    for (earlier, later), pose in poses.items():
        start = starts[(earlier, later)]
        if earlier in depth:
            problems.append(((earlier, later), earlier, later, pose, start))
        else:
            problems.append(((earlier, later), later, earlier, se3_inverse(pose), se3_inverse(start)))
    batch = frames[0].shape[0]
    start_K = [intrinsics[snippet.centre] if cfg.pose_alignment_focal else intrinsics[target]
               for _, target, _, _, _ in problems]
    fitted = align_pose_photometric(
        torch.cat([frames[target] for _, target, _, _, _ in problems]).float(),
        torch.cat([frames[source] for _, _, source, _, _ in problems]).float(),
        torch.cat([depth[target] for _, target, _, _, _ in problems]),
        torch.cat(start_K).detach(),
        torch.cat([start for _, _, _, _, start in problems]),
        steps=cfg.pose_alignment_steps, lr=cfg.pose_alignment_lr,
        mask=torch.cat([valid[target] for _, target, _, _, _ in problems]),
        focal_groups=torch.arange(batch).repeat(len(problems)) if cfg.pose_alignment_focal else None)
    aligned = {}
    for (pair, target, _, pose, _), refined in zip(problems, fitted.source_from_target.split(batch)):
        correction = refined @ se3_inverse(pose.detach())
        refined_with_grad = correction @ pose
        aligned[pair] = refined_with_grad if target == pair[0] else se3_inverse(refined_with_grad)
    return aligned, fitted.K[:batch] if cfg.pose_alignment_focal else None
