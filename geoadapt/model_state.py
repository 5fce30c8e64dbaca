"""The one object geoadapt keeps on a model: what it attached (adapters, with their configs) and built it from.

Save, load, export, checkpoints and reports read this object instead of attributes hung on the model one by one.
:func:`model_state` gives it, creating an empty one on a model fresh from ``create_backbone``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Dict, Optional

from torch import nn

if TYPE_CHECKING:
    from .recipe.schema import RecipeConfig

__all__ = ["AttachedAdapter", "ModelState", "model_state"]

STATE_ATTRIBUTE = "geoadapt_state"


@dataclass
class AttachedAdapter:
    """One attached adapter: its config dataclass and where it went in the model.

    Attributes:
        config: the adapter's config dataclass (``LoraAdapterConfig``, ``DRMConfig``, ...).
        placement: what the config resolved to on this model, for the record: LoRA's wrapped modules
            (``targeted``), the DRM's sites and feature levels (``injections``).
    """

    config: Any
    placement: Dict[str, Any] = field(default_factory=dict)

    def record(self) -> Dict[str, Any]:
        """The JSON form adapter files keep: the config's fields and the placement (tuples read back as lists)."""
        return json.loads(json.dumps({**dataclasses.asdict(self.config), **self.placement}, default=str))


@dataclass
class ModelState:
    """What geoadapt did to a model.

    Attributes:
        adapters: the attached adapters by registered name, in attach order.
        merged: adapters folded into the base weights (``geoadapt.merge_adapters``); an adapter file cannot hold them.
        description: a one-line account of the weights (backbone, pretrained file, adapter file), for reports.
        recipe: the recipe the model was built from (``geoadapt.load_run``), if any.
    """

    adapters: Dict[str, AttachedAdapter] = field(default_factory=dict)
    merged: Dict[str, AttachedAdapter] = field(default_factory=dict)
    description: str = ""
    recipe: Optional["RecipeConfig"] = None


def model_state(model: nn.Module) -> ModelState:
    """The :class:`ModelState` of ``model``, created empty on first use."""
    state = model.__dict__.get(STATE_ATTRIBUTE)
    if state is None:
        state = ModelState()
        model.__dict__[STATE_ATTRIBUTE] = state
    return state
