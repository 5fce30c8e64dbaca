"""``Objective``: the one interface through which the trainer trains anything (phases, parameter groups, forward)."""

from __future__ import annotations

from typing import Any, ClassVar, Dict, List, Optional, Tuple, Type, TypeVar

import torch
from torch import nn

from geoadapt.checks import check_choice
from geoadapt.plugins.losses.common import Terms

__all__ = ["Objective", "config_or_fields"]

ConfigT = TypeVar("ConfigT")


def config_or_fields(config_class: Type[ConfigT], config: Optional[ConfigT], fields: Dict[str, Any]) -> ConfigT:
    """``config``, or a ``config_class`` built from its ``fields`` (a recipe's flat keys); both at once is an error."""
    if config is not None and fields:
        raise TypeError(f"give either a {config_class.__name__} or its fields as keyword arguments, not both")
    return config if config is not None else config_class(**fields)


class Objective(nn.Module):
    """What a recipe's ``objective.name`` builds: named phases run in order at every step, each with its own optimiser.

    Subclasses set ``phases`` and implement ``forward(batch, model, phase) -> (loss, terms)`` (``terms``: named,
    detached 0-dim tensors for the logs). A one-phase objective inherits ``parameter_groups``: the model's trainable
    parameters and the objective's own; an objective of several phases says which parameters each phase trains.
    The objective is moved to the model's device and checkpointed with its ``state_dict``.
    """

    phases: ClassVar[Tuple[str, ...]] = ("main",)

    def parameter_groups(self, model: nn.Module) -> Dict[str, List[nn.Parameter]]:
        """``{phase: parameters it optimises}``; the default serves one-phase objectives only."""
        if len(self.phases) != 1:
            raise NotImplementedError(f"{type(self).__name__} has the phases {self.phases} and must say in "
                                      "parameter_groups() which parameters each of them trains")
        trainable = [p for p in model.parameters() if p.requires_grad]
        return {self.phases[0]: trainable + list(self.parameters())}

    def check_phase(self, phase: str) -> None:
        """Raise a ValueError naming the valid phases when ``phase`` is not one of them."""
        check_choice(phase, "phase", self.phases)

    def forward(self, batch: Dict[str, Any], model: nn.Module, phase: str) -> Tuple[torch.Tensor, Terms]:
        raise NotImplementedError(f"{type(self).__name__} must implement forward(batch, model, phase)")
