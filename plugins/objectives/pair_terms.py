"""The terms of the ColonAdapter objective's main phase, each a registered function of the :class:`PairGeometry`.

Each returns its unweighted value (a scalar that keeps its graph) and any other values it logs; the recipe's weights
(``ColonAdapterConfig.main_terms``) sum them. Photometric, appearance and smoothness terms average over the scales;
a target group's sources are averaged (the official "sum of the two sources / 2"). The term by term account is in
``docs/objective.md``.
"""

from __future__ import annotations

from typing import List, Tuple

import torch

from geoadapt.geometry import se3_inverse
from geoadapt.plugins.losses.common import Terms, masked_mean
from geoadapt.plugins.losses.focal import focal_consistency_loss
from geoadapt.plugins.losses.geometry import bidirectional_flow_consistency, bidirectional_pose_consistency
from geoadapt.plugins.losses.photometric import confidence_weighted_loss
from geoadapt.plugins.losses.registration import appearance_constraint_term
from geoadapt.plugins.losses.smoothness import appearance_smoothness, depth_smoothness_loss
from geoadapt.registry import OBJECTIVE_TERMS

from .pair_geometry import PairGeometry

__all__ = ["confidence_weighted", "photometric_centre", "photometric_partner", "appearance_constraint",
           "appearance_smoothness_term", "depth_smoothness", "geometry_flow", "geometry_pose", "focal_consistency",
           "focal_alignment"]


def _mean_over_scales(per_scale: List[torch.Tensor]) -> torch.Tensor:
    return torch.stack(per_scale).mean()


def _plain_photometric(geometry: PairGeometry, target: int) -> torch.Tensor:
    """The masked mean photometric error of ``target``'s reconstructions, averaged over its sources and scales."""
    pairs = [pair for pair in geometry.snippet.pairs if pair[0] == target]
    return _mean_over_scales([torch.stack([masked_mean(geometry.errors[pair][scale], geometry.masks[pair])
                                           for pair in pairs]).mean() for scale in range(geometry.scales)])


@OBJECTIVE_TERMS.register("confidence_weighted")
def confidence_weighted(geometry: PairGeometry, *, beta: float = 0.2) -> Tuple[torch.Tensor, Terms]:
    """Eq. 5, first part: mean of ``C * l - beta * log C`` on the centre frame, C = C^(c;c) (can be negative).
    Also logs ``log_confidence``."""
    centre = geometry.snippet.centre
    pairs = [pair for pair in geometry.snippet.pairs if pair[0] == centre]
    losses, logs = [], []
    for scale in range(geometry.scales):
        per_pair = [confidence_weighted_loss(geometry.errors[pair][scale], geometry.confidence, geometry.masks[pair],
                                             beta=beta) for pair in pairs]
        losses.append(torch.stack([loss for loss, _ in per_pair]).mean())
        logs += [named["log_confidence"] for _, named in per_pair]
    return _mean_over_scales(losses), {"log_confidence": torch.stack(logs).mean()}


@OBJECTIVE_TERMS.register("photometric_centre")
def photometric_centre(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """The plain photometric error of the centre frame (the official code adds it; eq. 5 has no such term)."""
    return _plain_photometric(geometry, geometry.snippet.centre), {}


@OBJECTIVE_TERMS.register("photometric_partner")
def photometric_partner(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """Eq. 5, second part: the plain photometric error of the partner frame (the paper's t-1)."""
    return _plain_photometric(geometry, geometry.snippet.partner), {}


@OBJECTIVE_TERMS.register("appearance_constraint")
def appearance_constraint(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """The appearance net's transform constraint: calibrated target vs the registered source, over every pair."""
    predictions = geometry.predictions
    return _mean_over_scales([torch.stack([
        appearance_constraint_term(predictions.calibrated[pair][scale], predictions.registrations[pair].registered[0],
                                   predictions.registrations[pair].visible[0])
        for pair in geometry.snippet.pairs]).mean() for scale in range(geometry.scales)]), {}


@OBJECTIVE_TERMS.register("appearance_smoothness")
def appearance_smoothness_term(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """Smoothness of the appearance change, relaxed at the registration residual's edges, over every pair."""
    predictions, frames = geometry.predictions, geometry.snippet.frames
    return _mean_over_scales([torch.stack([
        appearance_smoothness(predictions.appearance_changes[pair][scale], frames[pair[0]],
                              predictions.registrations[pair].registered[0], predictions.registrations[pair].visible[0])
        for pair in geometry.snippet.pairs]).mean() for scale in range(geometry.scales)]), {}


@OBJECTIVE_TERMS.register("depth_smoothness")
def depth_smoothness(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """Edge-aware smoothness of both targets' mean-normalised depth at each scale, divided by 2^s."""
    frames = geometry.snippet.frames
    return _mean_over_scales([torch.stack([depth_smoothness_loss(depth, frames[target], scale=scale)[0]
                                           for target, depth in geometry.depth.items()]).mean()
                              for scale in range(geometry.scales)]), {}


@OBJECTIVE_TERMS.register("geometry_flow")
def geometry_flow(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """Eq. 6: each cross-view point map against the other pass's own map resampled through the flow net's flow
    (on the partner's grid into the centre and back), masked by its occlusion masks; trains the cross-view maps."""
    centre, partner = geometry.snippet.centre, geometry.snippet.partner
    into_centre = geometry.predictions.registrations[(partner, centre)]
    into_partner = geometry.predictions.registrations[(centre, partner)]
    return bidirectional_flow_consistency(
        geometry.forward_points, geometry.reverse_points, into_centre.flows[0], into_centre.visible[0],
        into_partner.flows[0], into_partner.visible[0], geometry.forward_valid, geometry.reverse_valid), {}


@OBJECTIVE_TERMS.register("geometry_pose")
def geometry_pose(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """Eq. 7: each cross-view point map moved by the (aligned) pose against the other pass's own map."""
    partner_from_centre = geometry.source_from_target[(geometry.snippet.centre, geometry.snippet.partner)]
    return bidirectional_pose_consistency(geometry.forward_points, geometry.reverse_points, partner_from_centre,
                                          se3_inverse(partner_from_centre), geometry.forward_valid,
                                          geometry.reverse_valid), {}


@OBJECTIVE_TERMS.register("focal_consistency")
def focal_consistency(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """The relative difference of the two targets' Weiszfeld focals, mean over the batch."""
    loss, _ = focal_consistency_loss(geometry.focal[geometry.snippet.centre], geometry.focal[geometry.snippet.partner])
    return loss, {}


@OBJECTIVE_TERMS.register("focal_alignment")
def focal_alignment(geometry: PairGeometry) -> Tuple[torch.Tensor, Terms]:
    """``|log f - log f_fitted|`` between each target's Weiszfeld focal and the focal the pose alignment fitted
    (needs ``pose_alignment_focal``); also logs ``focal_fitted``."""
    if geometry.fitted_focal is None:
        raise ValueError("the focal_alignment term needs objective.pose_alignment_focal=true (and "
                         "pose_alignment_steps), which fit the focal it compares with")
    fitted = geometry.fitted_focal
    loss = torch.stack([(focal.log() - fitted.log()).abs() for focal in geometry.focal.values()]).mean()
    return loss, {"focal_fitted": fitted.mean().detach()}
