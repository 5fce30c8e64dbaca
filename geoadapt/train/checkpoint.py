"""Training checkpoints: written atomically, holding everything an exact resume needs.

A checkpoint is one ``torch.save`` file with the trainable model weights (base weights that stay frozen are
rebuilt from the recipe's pretrained file), the objective's state, one optimiser and scheduler state per phase,
the step and stage counters, the data-sampler position, the RNG states (torch, CUDA, numpy, python) and the
resolved recipe. It is written to a temporary file in the same folder and moved over the old one with
``os.replace``, so a run killed at any moment leaves either the old or the new checkpoint, never half of one.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any, Dict, Set, Union

import numpy as np
import torch
from torch import nn

from ..adapters import is_adapter_key
from ..files import atomic_target

__all__ = ["atomic_save", "load_checkpoint", "rng_state", "set_rng_state", "trainable_state_dict",
           "load_trainable_state_dict"]

CHECKPOINT_VERSION = 1


def atomic_save(payload: Any, path: Union[str, Path]) -> None:
    """``torch.save(payload)`` to ``path`` through a temporary file in the same folder and ``os.replace``; a full
    disk is an ``OSError(ENOSPC)`` naming ``path`` (:func:`geoadapt.files.atomic_target`)."""
    # Through a Python stream: a full disk is then an OSError(ENOSPC), not C++'s wordless "iostream error".
    with atomic_target(path) as temporary, open(temporary, "wb") as stream:
        torch.save(payload, stream)


def load_checkpoint(path: Union[str, Path]) -> Dict[str, Any]:
    """Read a checkpoint written by the trainer (``weights_only``: no code runs from the file)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    from ..weights import read_torch_file

    payload = read_torch_file(path)
    if not isinstance(payload, dict) or payload.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path} is not a geoadapt training checkpoint (version {CHECKPOINT_VERSION})")
    return payload


def rng_state() -> Dict[str, Any]:
    """The torch, CUDA, numpy and python RNG states, in a form ``torch.load(weights_only=True)`` accepts."""
    numpy_state = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"keys": torch.from_numpy(numpy_state[1].astype(np.int64)), "pos": numpy_state[2],
                  "has_gauss": numpy_state[3], "cached_gaussian": numpy_state[4]},
        "python": _python_state_to_plain(random.getstate()),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    numpy_state = state["numpy"]
    np.random.set_state(("MT19937", numpy_state["keys"].numpy().astype(np.uint32), int(numpy_state["pos"]),
                         int(numpy_state["has_gauss"]), float(numpy_state["cached_gaussian"])))
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _python_state_to_plain(state: Any) -> Any:
    version, internal, gauss = state
    return [version, list(internal), gauss]


def _frozen_base_names(model: nn.Module) -> Set[str]:
    """Base parameters that do not train: the recipe's pretrained file restores them, the checkpoint skips them."""
    return {name for name, p in model.named_parameters() if not p.requires_grad and not is_adapter_key(model, name)}


def trainable_state_dict(model: nn.Module) -> Dict[str, torch.Tensor]:
    """The model's state dict without the frozen base parameters (adapters, trained base weights, buffers)."""
    frozen = _frozen_base_names(model)
    return {name: value.detach().cpu().clone() for name, value in model.state_dict().items() if name not in frozen}


def load_trainable_state_dict(model: nn.Module, state: Dict[str, torch.Tensor]) -> None:
    """Load :func:`trainable_state_dict` output; any key missing beyond the frozen base ones is an error."""
    own = model.state_dict()
    expected = set(own) - _frozen_base_names(model)
    missing = sorted(expected - set(state))
    unexpected = sorted(set(state) - set(own))
    reshaped = [f"{k} {list(state[k].shape)} vs {list(own[k].shape)}" for k in sorted(set(state) & set(own))
                if tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or reshaped:
        parts = [f"{len(keys)} {label} {keys[:4]}" for label, keys in
                 (("missing", missing), ("unexpected", unexpected), ("of other shapes", reshaped)) if keys]
        raise ValueError(f"checkpoint does not fit this model ({type(model).__name__}): {', '.join(parts)}")
    result = model.load_state_dict(state, strict=False)  # strict=False only for the frozen base, checked above
    if result.unexpected_keys:
        raise ValueError(f"unexpected checkpoint keys {result.unexpected_keys[:5]}")
