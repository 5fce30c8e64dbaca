"""Writing an (adapted, merged) DUSt3R as an official checkpoint: ``{'args': Namespace(model=...), 'model': ...}``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Dict

import torch

from geoadapt.files import atomic_target
from geoadapt.registry import EXPORTERS

from .loading import complete_state_dict

__all__ = ["write_official_pth"]


@EXPORTERS.register("dust3r-pth")
def write_official_pth(model, state_dict: Dict[str, torch.Tensor], path: Path) -> None:
    """``torch.save`` of what the official ``load_model`` reads: ``args.model`` (the constructor string) and
    ``model`` (exactly the official keys, the DPT heads' ``layer_rn.N`` aliases included)."""
    config = model.dust3r_config
    payload = {"args": argparse.Namespace(model=config.constructor_string()),
               "model": complete_state_dict(state_dict, config)}
    with atomic_target(path) as temporary:
        torch.save(payload, temporary)


write_official_pth.family = "dust3r"
