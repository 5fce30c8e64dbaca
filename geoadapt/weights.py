"""Reading checkpoint files safely, from local files only, and loading them strictly with clear reports.

Handles ``.safetensors``, ``.pth`` / ``.pt`` / ``.bin`` (``torch.load(weights_only=True)``; only an explicit
allow-list of extra classes such as ``argparse.Namespace``), Hugging Face style folders (``config.json`` plus
``model.safetensors`` or ``pytorch_model.bin``) and ``org/name`` repository ids already in the local Hugging
Face cache. Nothing here ever downloads.
"""

from __future__ import annotations

import json
import os
import pickle
import re
from pathlib import Path
from typing import Any, Dict, Iterable, Mapping, Optional, Sequence, Tuple, Union

import torch
from torch import nn

__all__ = ["CheckpointError", "resolve_pretrained", "read_checkpoint", "read_torch_file", "read_config_json",
           "load_strict", "unshared_tensors"]

PathLike = Union[str, os.PathLike]

WEIGHT_FILES = ("model.safetensors", "pytorch_model.bin", "model.pt", "model.pth")


class CheckpointError(ValueError):
    """A checkpoint that cannot be read, or that does not fit the model."""


def _hf_cache_dirs() -> Iterable[Path]:
    if os.environ.get("HF_HUB_CACHE"):
        yield Path(os.environ["HF_HUB_CACHE"])
    home = Path(os.environ.get("HF_HOME", Path.home() / ".cache" / "huggingface"))
    yield home / "hub"


def resolve_pretrained(source: PathLike) -> Path:
    """Turn ``source`` into a local file or folder: an existing path, or an ``org/name`` id in the local HF cache.

    Raises:
        CheckpointError: nothing local matches (no download is ever attempted).
    """
    path = Path(source).expanduser()
    if path.exists():
        return path
    text = str(source)
    if text.count("/") == 1 and not text.startswith((".", "/")):
        org, name = text.split("/")
        for cache in _hf_cache_dirs():
            snapshots = cache / f"models--{org}--{name}" / "snapshots"
            if snapshots.is_dir():
                revisions = sorted(snapshots.iterdir(), key=lambda p: p.stat().st_mtime, reverse=True)
                if revisions:
                    return revisions[0]
        raise CheckpointError(f"{text!r} is neither a local path nor a repository in the local Hugging Face cache "
                              f"(looked in {', '.join(str(c) for c in _hf_cache_dirs())}); geoadapt never downloads: "
                              "download the files yourself and pass their path")
    raise CheckpointError(f"checkpoint {text!r} does not exist")


def _weights_file_in(folder: Path) -> Path:
    for name in WEIGHT_FILES:
        if (folder / name).is_file():
            return folder / name
    raise CheckpointError(f"folder {folder} holds none of {', '.join(WEIGHT_FILES)}")


def read_config_json(folder: Path) -> Optional[Dict[str, Any]]:
    """The ``config.json`` of a Hugging Face style folder (``Infinity`` tokens allowed), or None if absent."""
    config_file = folder / "config.json"
    if not config_file.is_file():
        return None
    try:
        return json.loads(config_file.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{config_file} is not valid JSON: {error}") from None


def read_checkpoint(source: PathLike, safe_globals: Sequence[type] = ()) -> Tuple[Any, Optional[Dict[str, Any]], Path]:
    """Read a checkpoint without running code.

    Args:
        source: a weights file, a Hugging Face style folder, or an ``org/name`` id in the local HF cache.
        safe_globals: extra classes a pickle may contain (for example ``argparse.Namespace``).

    Returns:
        ``(content, config, weights_path)``: the deserialised object (a state dict for safetensors; whatever was
        saved for torch files), the folder's ``config.json`` (None for a bare file) and the file read.

    Raises:
        CheckpointError: unreadable file, or a pickle that refers to anything outside the allow-list.
    """
    path = resolve_pretrained(source)
    config = None
    if path.is_dir():
        config = read_config_json(path)
        path = _weights_file_in(path)
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        try:
            return load_file(str(path)), config, path
        except Exception as error:
            raise CheckpointError(f"cannot read safetensors file {path}: {error}") from None
    return read_torch_file(path, safe_globals), config, path


ZIP_MAGIC = b"PK\x03\x04"
PICKLE_PROTOCOL_2_PLUS = b"\x80"


def read_torch_file(path: Path, safe_globals: Sequence[type] = ()) -> Any:
    """``torch.load(path, weights_only=True)`` with an error that says what the file is when it cannot be read.

    Raises:
        CheckpointError: the file is empty, not a torch file, cut short, or holds objects outside the allow-list
            (a pickle that could run code).
    """
    with open(path, "rb") as stream:
        head = stream.read(4)
    if not head:
        raise CheckpointError(f"checkpoint {path} is empty (0 bytes): a save that did not finish, or a failed copy")
    if not head.startswith((ZIP_MAGIC, PICKLE_PROTOCOL_2_PLUS)):
        raise CheckpointError(f"{path} is not a checkpoint: a torch file starts with a zip or pickle header, this "
                              f"one with {head!r} (a text file or another format renamed?)")
    try:
        with torch.serialization.safe_globals(list(safe_globals)):
            return torch.load(str(path), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        if "Weights only load failed" not in str(error):
            raise CheckpointError(f"checkpoint {path} is damaged ({error})") from None
        refused = re.search(r"(?:Unsupported global: GLOBAL|unsupported GLOBAL) ([\w.]+)", str(error))
        raise CheckpointError(f"refused to load {path}: it holds objects that could run code when loaded "
                              f"({refused.group(1) if refused else 'a non-tensor object'}); only tensors and plain "
                              "containers are read") from None
    except (RuntimeError, EOFError, OSError) as error:  # torch's zip reader: RuntimeError or EINVAL
        size = path.stat().st_size
        raise CheckpointError(f"checkpoint {path} is truncated or damaged ({size} bytes; "
                              f"{type(error).__name__}: {str(error).split('. ')[0] or 'ends early'})") from None


def load_strict(module: nn.Module, state_dict: Mapping[str, torch.Tensor], *, source: str = "checkpoint",
                hint: str = "", shown: int = 10, assign: bool = False) -> None:
    """``module.load_state_dict(state_dict, strict=True)`` with a readable report of what does not fit.

    ``assign=True`` makes the checkpoint's tensors the parameters (for a module built on the meta device).

    Raises:
        CheckpointError: listing the first ``shown`` missing, unexpected and mis-shaped keys, plus ``hint``.
    """
    own = module.state_dict()
    missing = [k for k in own if k not in state_dict]
    unexpected = [k for k in state_dict if k not in own]
    mismatched = [f"{k}: checkpoint {list(state_dict[k].shape)} vs model {list(own[k].shape)}"
                  for k in own if k in state_dict and tuple(state_dict[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or mismatched:
        parts = [f"{source} does not fit {type(module).__name__}:"]
        for label, keys in (("missing", missing), ("unexpected", unexpected), ("shape mismatch", mismatched)):
            if keys:
                more = f" ... (+{len(keys) - shown} more)" if len(keys) > shown else ""
                parts.append(f"  {len(keys)} {label}: {', '.join(keys[:shown])}{more}")
        if hint:
            parts.append(f"  {hint}")
        raise CheckpointError("\n".join(parts))
    module.load_state_dict(state_dict, strict=True, assign=assign)


def unshared_tensors(state_dict: Mapping[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
    """``state_dict`` detached, on the CPU and contiguous, as ``safetensors`` writes it: a tensor sharing memory
    with an earlier one (a module listed under two names, as MASt3R's DPT head lists its ``layer*_rn``) is copied,
    since safetensors refuses shared memory; every key stays, so the file still loads strictly."""
    seen = set()
    tensors = {}
    for key, value in state_dict.items():
        value = value.detach().cpu().contiguous()
        pointer = value.untyped_storage().data_ptr()
        if value.numel() and pointer in seen:
            value = value.clone()
        seen.add(pointer)
        tensors[key] = value
    return tensors
