"""``ColonAdapterObjective``: the self-supervised objective of ColonAdapter (RA-L 2025), faults of the official
code fixed. The mapping of every term to the paper and to the official weights is in ``docs/objective.md``.

A step runs the nets on a snippet (:mod:`.pair_geometry` says which frames), computes the pair geometry once and
sums the registered terms the config lists (:meth:`ColonAdapterConfig.main_terms`), so a recipe swaps or drops a
term without editing this class.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any, Dict, List, Optional, Tuple

import torch
from torch import nn

from geoadapt.checks import check_shape
from geoadapt.plugins.affiliation.registration import Registration, register
from geoadapt.plugins.losses.common import Terms
from geoadapt.plugins.losses.registration import flow_registration_loss
from geoadapt.registry import NETWORKS, OBJECTIVES

from .base import Objective, config_or_fields
from .colonadapter_config import ColonAdapterConfig
from .pair_geometry import Pair, PairGeometry, Predictions, Snippet, pair_geometry, snippet_frames
from .terms import weighted_sum

__all__ = ["ColonAdapterObjective", "build_network"]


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


@OBJECTIVES.register("colonadapter")
class ColonAdapterObjective(Objective):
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
        self.config = config_or_fields(ColonAdapterConfig, config, options)
        cfg = self.config
        self.terms = cfg.main_terms()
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
        self.check_phase(phase)
        snippet = snippet_frames(batch, self.config.pair_offset)
        if phase == "flow":
            return self._flow_phase(snippet)
        if model is None:
            raise ValueError("the 'main' phase needs the backbone model")
        geometry = self.pair_geometry(snippet, model, self._known_intrinsics(batch, len(snippet.frames)))
        with _full_precision(snippet.frames[0]):
            loss, terms = weighted_sum(self.terms, geometry)
        focal_centre = geometry.focal[snippet.centre].mean().detach()
        return loss, {**terms, "focal_centre": focal_centre, "total": loss.detach()}

    def pair_geometry(self, snippet: Snippet, model: nn.Module, known_K: Optional[torch.Tensor] = None
                      ) -> PairGeometry:
        """Run the backbone and the nets on ``snippet`` and compute what the main phase's terms read."""
        with torch.no_grad():  # the flow net is trained by its own phase only
            registrations = self._register(snippet)
        frames, offsets = snippet.frames, snippet.offsets
        forward, reverse = model.forward_both_orders(torch.stack([frames[snippet.centre], frames[snippet.partner]],
                                                                 dim=1))
        # The pose net sees each pair of frames in time order, all pairs in one batch; the opposite direction is
        # the exact inverse.
        ordered = sorted({tuple(sorted(pair, key=offsets.__getitem__)) for pair in snippet.pairs})
        later_from_earlier = self.pose_net(torch.cat([frames[earlier] for earlier, _ in ordered]),
                                           torch.cat([frames[later] for _, later in ordered])).float()
        calibrated, changes = self._calibrate(registrations, frames)
        predictions = Predictions(forward, reverse, dict(zip(ordered, later_from_earlier.split(frames[0].shape[0]))),
                                  registrations, calibrated, changes)
        with _full_precision(frames[0]):
            return pair_geometry(snippet, predictions, self.config, known_K)

    # -- pieces ---------------------------------------------------------------------------------------------------

    def _known_intrinsics(self, batch: Dict[str, Any], frames: int) -> Optional[torch.Tensor]:
        """The batch's ``K [B, T, 3, 3]`` with ``known_intrinsics``, else None."""
        if not self.config.known_intrinsics:
            return None
        if "K" not in batch:
            raise KeyError(f"known_intrinsics=True needs batch['K'] [B, T, 3, 3]; the batch has {sorted(batch)}")
        check_shape(batch["K"], "batch['K']", f"B {frames} 3 3")
        return batch["K"]

    def _register(self, snippet: Snippet) -> Dict[Pair, Registration]:
        """Register every (target, source) pair, all pairs in one batched flow-net call."""
        frames = snippet.frames
        sources = torch.cat([frames[source] for _, source in snippet.pairs])
        targets = torch.cat([frames[target] for target, _ in snippet.pairs])
        stacked = register(self.flow_net, sources, targets, scales=self.config.scales,
                           occlusion=self.config.occlusion, threshold=self.config.visibility_threshold)
        return dict(zip(snippet.pairs, stacked.split(frames[0].shape[0])))

    def _calibrate(self, registrations: Dict[Pair, Registration], frames: List[torch.Tensor]
                   ) -> Tuple[Dict[Pair, List[torch.Tensor]], Dict[Pair, List[torch.Tensor]]]:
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

    def _flow_phase(self, snippet: Snippet) -> Tuple[torch.Tensor, Terms]:
        cfg = self.config
        losses, terms = [], _TermMeans()
        registrations = self._register(snippet)
        with torch.no_grad():
            calibrated, _ = self._calibrate(registrations, snippet.frames)
        with _full_precision(snippet.frames[0]):
            for pair in snippet.pairs:
                registration = registrations[pair]
                for scale in range(cfg.scales):
                    loss, named = flow_registration_loss(
                        registration.registered[scale], calibrated[pair][scale], registration.visible[scale],
                        registration.flows[scale], scale=scale, flow_smoothness=cfg.flow_smoothness)
                    losses.append(loss)
                    terms.add(named)
            loss = torch.stack(losses).mean()
        return loss, {**terms.means(), "total": loss.detach()}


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
