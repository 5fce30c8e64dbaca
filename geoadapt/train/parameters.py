"""Which parameters train at the start of a run: each phase's parameters and the counts the trainer logs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Sequence

from torch import nn

from ..adapters import is_adapter_key

__all__ = ["phase_parameters", "ParameterReport", "parameter_report"]


def phase_parameters(objective: nn.Module, model: nn.Module, phases: Sequence[str]) -> Dict[str, List[nn.Parameter]]:
    """The trainable parameters of each phase, from ``objective.parameter_groups(model)``.

    Frozen parameters are dropped; a parameter in two phases, a phase the objective does not know, or a
    trainable model parameter that no phase optimises is an error (it would silently never train).
    """
    groups = objective.parameter_groups(model)
    unknown = [p for p in phases if p not in groups]
    if unknown:
        raise ValueError(f"objective.parameter_groups has no group for phase(s) {unknown}; it has {list(groups)}")
    owner: Dict[int, str] = {}
    result: Dict[str, List[nn.Parameter]] = {}
    for phase in objective.phases:
        kept = []
        for parameter in groups.get(phase, []):
            if not parameter.requires_grad or id(parameter) in owner and owner[id(parameter)] == phase:
                continue
            if id(parameter) in owner:
                raise ValueError(f"a parameter is in the groups of both phase {owner[id(parameter)]!r} and {phase!r}")
            owner[id(parameter)] = phase
            kept.append(parameter)
        result[phase] = kept
    orphans = [name for name, p in model.named_parameters() if p.requires_grad and id(p) not in owner]
    if orphans:
        raise ValueError(f"{len(orphans)} trainable model parameters are in no phase of the objective, e.g. "
                         f"{orphans[:3]}; freeze them in the recipe or fix the objective's parameter_groups")
    return result


@dataclass
class ParameterReport:
    """Parameter counts at the start of training."""

    base_trainable: int
    base_frozen: int
    adapter_trainable: int
    adapter_frozen: int
    objective_trainable: int

    def __str__(self) -> str:
        total = self.base_trainable + self.base_frozen + self.adapter_trainable + self.adapter_frozen
        return (f"parameters: backbone {self.base_trainable:,} trainable / {self.base_frozen:,} frozen; "
                f"adapters {self.adapter_trainable:,} trainable / {self.adapter_frozen:,} frozen "
                f"(model total {total:,}); objective nets {self.objective_trainable:,} trainable")


def parameter_report(model: nn.Module, objective: nn.Module) -> ParameterReport:
    """How many parameters of the backbone, its adapters and the objective's own nets train."""
    counts = {"base_trainable": 0, "base_frozen": 0, "adapter_trainable": 0, "adapter_frozen": 0}
    for name, parameter in model.named_parameters():
        kind = "adapter" if is_adapter_key(model, name) else "base"
        counts[f"{kind}_{'trainable' if parameter.requires_grad else 'frozen'}"] += parameter.numel()
    model_ids = {id(p) for p in model.parameters()}
    objective_trainable = sum(p.numel() for p in objective.parameters() if p.requires_grad and id(p) not in model_ids)
    return ParameterReport(objective_trainable=objective_trainable, **counts)
