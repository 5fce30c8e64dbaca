"""Running the registered protocols on a data set: one streaming pass over the pairs (t, t+1); each protocol then
gives its result (the pose protocol runs its clips then).

Example:
    >>> from geoadapt.eval import EvalSettings, dataset_frame_size, evaluate, load_model, open_eval_dataset
    >>> loaded = load_model(backbone="dust3r_tiny")
    >>> dataset = open_eval_dataset("simcol3d", "/data/SimCol3D", split="test")                # doctest: +SKIP
    >>> image_size = loaded.image_size or loaded.input_size(dataset_frame_size(dataset))     # doctest: +SKIP
    >>> settings = EvalSettings(image_size=image_size, protocols=["depth", "pose"], max_depth=150.0)  # doctest: +SKIP
    >>> results = evaluate(loaded.model, dataset, settings)                                   # doctest: +SKIP
    >>> results = evaluate(loaded.model, dataset, image_size=image_size, protocols=["depth"])  # doctest: +SKIP
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence, Tuple

import torch
from torch.utils.data import DataLoader, Dataset

from ..predict import fit_images, predict_pairs
from ..registry import DATASETS, PROTOCOLS
from .frame_locations import FrameLocations
from .protocol import PairBatch, Protocol
from .settings import EvalSettings, settings_with

__all__ = ["EvalContext", "open_eval_dataset", "dataset_frame_size", "dataset_depth_cap", "evaluate",
           "pair_positions"]


@dataclass
class EvalContext:
    """What a protocol is built from (:meth:`Protocol.build`): the settings, and the model and the frames' locations
    for a protocol that predicts again after the pass (the pose clips)."""

    settings: EvalSettings
    model: torch.nn.Module
    device: torch.device
    frames: FrameLocations


def open_eval_dataset(name: str, root: str, split: Optional[str] = None, **options: Any) -> Dataset:
    """Open a registered data set for evaluation at its own resolution, as pair samples (offsets 0, 1).

    ``split=None`` means every sequence under ``root`` (the data set's ``"all"``).
    """
    spec = DATASETS.get(name)
    parameters = inspect.signature(spec.open).parameters.values()
    if any(p.name == "offsets" or p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        options.setdefault("offsets", (0, 1))
    return spec.open(root, split=split or "all", **options)


def dataset_frame_size(dataset: Dataset) -> Tuple[int, int]:
    """``(H, W)`` of an evaluation data set's frames: its sequences' ``image_size`` for a ``SnippetDataset`` (no
    frame is read), else the first sample's images.

    Raises:
        ValueError: the sequences' frames differ in size (one model input size cannot follow all of them).
    """
    from ..data.snippets import SnippetDataset

    if isinstance(dataset, SnippetDataset):
        sizes = {tuple(int(side) for side in sequence.image_size): sequence.name for sequence in dataset.sequences}
        if len(sizes) > 1:
            listed = ", ".join(f"{name}: {h}x{w}" for (h, w), name in sizes.items())
            raise ValueError(f"the data set's sequences have frames of different sizes ({listed}); give the model "
                             "input size explicitly (--size, image_size or a recipe data.size [h, w])")
        return next(iter(sizes))
    height, width = dataset[0]["images"].shape[-2:]
    return int(height), int(width)


def dataset_depth_cap(name: str) -> Optional[float]:
    """The evaluation depth cap of a registered data set: ``spec.eval_depth_cap`` (the protocol's, e.g. 150 mm on
    SimCol3D), else the upper end of its valid range ``spec.depth_cap``, else None."""
    spec = DATASETS.get(name)
    cap = getattr(spec, "eval_depth_cap", None)
    if cap is None:
        cap = getattr(spec, "depth_cap", None)
    return None if cap is None else float(cap)


def pair_positions(offsets: Sequence[int]) -> Tuple[int, int]:
    """Positions in a snippet of frame t (offset 0) and of its partner, the next later frame."""
    offsets = [int(o) for o in offsets]
    if 0 not in offsets or not any(o > 0 for o in offsets):
        raise ValueError(f"evaluation needs snippets holding frame t (offset 0) and a later frame; got offsets "
                         f"{offsets}")
    later = min(o for o in offsets if o > 0)
    return offsets.index(0), offsets.index(later)


def _check_sample(sample: Dict[str, Any], protocols: Dict[str, Protocol]) -> Tuple[int, int]:
    for key in ("images", "sequence", "frame_index"):
        if key not in sample:
            raise KeyError(f"data set samples lack {key!r} (they hold {sorted(sample)}); see docs/explanation/architecture.md")
    for name, protocol in protocols.items():
        missing = [key for key in protocol.requires if key not in sample]
        if missing:
            raise ValueError(f"protocol {name!r} needs ground-truth {', '.join(missing)}, which this data "
                             f"set's samples do not hold (they hold {sorted(sample)})")
    offsets = sample["offsets"].tolist() if "offsets" in sample else list(range(len(sample["images"])))
    return pair_positions(offsets)


def _pair_batch(batch: Dict[str, Any], positions: Tuple[int, int], framing) -> PairBatch:
    """The ground truth of a collated batch at the positions of frame t and its partner."""
    centre, partner = positions
    return PairBatch(sequence=list(batch["sequence"]), frame_index=batch["frame_index"][:, [centre, partner]],
                     framing=framing, depth=batch["depth"][:, centre] if "depth" in batch else None,
                     K=batch["K"][:, centre] if "K" in batch else None,
                     world_from_cam=batch["world_from_cam"][:, [centre, partner]]
                     if "world_from_cam" in batch else None)


def _stream(context: EvalContext, dataset: Dataset, protocols: Dict[str, Protocol],
            positions: Tuple[int, int]) -> None:
    """The one pass: every batch of pairs framed, predicted and fed to every protocol."""
    from tqdm import tqdm

    settings = context.settings
    needs_poses = any(protocol.needs_poses for protocol in protocols.values())
    loader = DataLoader(dataset, batch_size=settings.batch_size, shuffle=False, num_workers=settings.num_workers)
    for batch in tqdm(loader, desc="eval", unit="batch", disable=not settings.progress):
        model_images, framing = fit_images(batch["images"][:, list(positions)], settings.image_size,
                                           settings.framing_mode)
        prediction = predict_pairs(context.model, model_images.to(context.device), poses=needs_poses,
                                   pose_method=settings.pose_method)
        pair_batch = _pair_batch(batch, positions, framing)
        context.frames.add(pair_batch.sequence, pair_batch.frame_index, positions)
        for protocol in protocols.values():
            protocol.update(prediction, pair_batch)


def evaluate(model: torch.nn.Module, dataset: Dataset, settings: Optional[EvalSettings] = None, *,
             device: Optional[torch.device] = None, **fields: Any) -> Dict[str, Any]:
    """Evaluate ``model`` on ``dataset`` with the protocols of ``settings``.

    Args:
        model: a pair backbone in eval mode.
        dataset: snippet samples (docs/explanation/architecture.md) holding frame t (offset 0) and a later frame.
        settings: what to run and how (:class:`EvalSettings`).
        device: where the model runs (default: the model's).
        fields: :class:`EvalSettings` fields, replacing those of ``settings`` (or all of them without it:
            ``evaluate(model, dataset, image_size=(h, w), protocols=["depth"])``).

    Returns:
        ``{"protocols": {name: {"metrics", "per_sequence", "settings", ...}}, "settings": {...}}``.
    """
    settings = settings_with(settings, fields)
    if len(dataset) == 0:
        raise ValueError("the data set holds no samples: check its root and split")
    context = EvalContext(settings, model, device or next(model.parameters()).device, FrameLocations(dataset))
    protocols = {name: PROTOCOLS.get(name).build(context) for name in settings.protocols}
    _stream(context, dataset, protocols, _check_sample(dataset[0], protocols))
    results = {name: protocol.result() for name, protocol in protocols.items()}
    return {"protocols": results,
            "settings": {"image_size": list(settings.image_size), "framing": settings.framing_mode,
                         "pair": "(t, t+1)", "pose_method": settings.pose_method, "seed": settings.seed,
                         "num_pairs": context.frames.count, "sequences": sorted(context.frames.places)}}
