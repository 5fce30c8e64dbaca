"""Helpers that several benchmark scripts share: image sizes from the command line, device clocks, process memory,
the colon pairs the zero-shot checks score and a pair model's depth of view 1."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any, Dict, Iterator, Optional, Sequence, Tuple, Union

import numpy as np
import torch


def parse_size(text: str) -> Tuple[int, int]:
    """``"224"`` -> (224, 224); ``"384x512"`` -> (H, W) = (384, 512)."""
    parts = [int(part) for part in text.lower().split("x")]
    if len(parts) not in (1, 2):
        raise ValueError(f"size {text!r}: give H or HxW, e.g. 224 or 384x512")
    return (parts[0], parts[0]) if len(parts) == 1 else (parts[0], parts[1])


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work, so that a clock read after it covers that work."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def process_status_mib(field: str) -> Optional[float]:
    """A memory line of Linux ``/proc/self/status`` (``VmRSS``, ``VmHWM``) in MiB, or None elsewhere."""
    try:
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith(f"{field}:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def child_result(command: Sequence[str]) -> Dict[str, Any]:
    """The JSON object on the last line a child process prints: one measurement per process, so that its peak
    memory is its own."""
    return json.loads(subprocess.run(list(command), check=True, capture_output=True, text=True).stdout.splitlines()[-1])


def colon_pairs(colon: Path,
                split: Union[str, Sequence[str]] = "all") -> Iterator[Tuple[str, int, torch.Tensor, Any]]:
    """The pairs (t, t-1), every other t, of synthetic colon sequences at 128 px (view 1 is frame t):
    ``(sequence, frame t, images [2, 3, H, W], frame t's depth [H, W] as numpy)``.

    Args:
        colon: sequences in the SimCol3D layout.
        split: ``"all"`` or sequence names.
    """
    import geoadapt.data  # noqa: F401  (registers the data sets)
    from geoadapt.registry import DATASETS

    dataset = DATASETS.get("simcol3d").open(str(colon), split=split, offsets=[-1, 0], size=[128, 128])
    for index in range(0, len(dataset), 2):
        sample = dataset[index]
        yield (sample["sequence"], int(sample["frame_index"][-1]), sample["images"].flip(0),
               sample["depth"][-1].numpy())


def model_depth(model: torch.nn.Module, images: torch.Tensor) -> np.ndarray:
    """View 1's z-depth ``[H, W]`` of the pair ``images [2, 3, H, W]``."""
    with torch.no_grad():
        return model(images[None]).points[0, 0, ..., 2].float().numpy()
