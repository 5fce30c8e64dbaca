"""Running the protocols on a data set: one streaming pass over the pairs (t, t+1), then the pose clips.

Example:
    >>> from geoadapt.eval import dataset_frame_size, evaluate, load_model, open_eval_dataset
    >>> loaded = load_model(backbone="dust3r_tiny")
    >>> dataset = open_eval_dataset("simcol3d", "/data/SimCol3D", split="test")                # doctest: +SKIP
    >>> image_size = loaded.image_size or loaded.input_size(dataset_frame_size(dataset))     # doctest: +SKIP
    >>> results = evaluate(loaded.model, dataset, protocols=["depth", "pose"], image_size=image_size,
    ...                    max_depth=150.0)                                                # doctest: +SKIP
"""

from __future__ import annotations

import inspect
import logging
from typing import Any, Dict, List, Optional, Sequence, Tuple

import torch
from torch.utils.data import DataLoader, Dataset

from ..checks import check_choice
from ..registry import DATASETS
from .depth_protocol import DepthProtocol
from .framing import fit_images
from .intrinsics_protocol import IntrinsicsProtocol
from .pairs import predict_pairs
from .pointmap_protocol import PointmapProtocol
from .pose_protocol import DEFAULT_CLIP_METHODS, SequencePoseProtocol, evaluate_clips
from .protocol import PairBatch, Protocol

__all__ = ["PROTOCOLS", "open_eval_dataset", "dataset_frame_size", "dataset_depth_cap", "evaluate", "pair_positions"]

logger = logging.getLogger("geoadapt.eval")

PROTOCOLS = ("depth", "pose", "pointmap", "intrinsics")
"""The protocols of ``geoadapt eval --protocol`` (``all`` runs every one)."""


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


def _protocols(names: Sequence[str], max_depth: Optional[float]) -> List[Protocol]:
    built = {"depth": lambda: DepthProtocol(max_depth), "pointmap": lambda: PointmapProtocol(max_depth),
             "intrinsics": IntrinsicsProtocol, "pose": SequencePoseProtocol}
    return [built[name]() for name in names]


def _check_sample(sample: Dict[str, Any], protocols: Sequence[Protocol]) -> Tuple[int, int]:
    for key in ("images", "sequence", "frame_index"):
        if key not in sample:
            raise KeyError(f"data set samples lack {key!r} (they hold {sorted(sample)}); see docs/explanation/architecture.md")
    for protocol in protocols:
        missing = [key for key in protocol.requires if key not in sample]
        if missing:
            raise ValueError(f"protocol {protocol.name!r} needs ground-truth {', '.join(missing)}, which this data "
                             f"set's samples do not hold (they hold {sorted(sample)})")
    offsets = sample["offsets"].tolist() if "offsets" in sample else list(range(len(sample["images"])))
    return pair_positions(offsets)


def evaluate(model: torch.nn.Module, dataset: Dataset, *, protocols: Sequence[str] = PROTOCOLS,
             image_size: Tuple[int, int], max_depth: Optional[float] = None, batch_size: int = 4,
             num_workers: int = 0, framing_mode: str = "crop", pose_method: str = "procrustes",
             clip_frames: int = 10, clip_stride: int = 1, seed: int = 0,
             clip_methods: Sequence[str] = DEFAULT_CLIP_METHODS, align_options: Optional[Dict[str, Any]] = None,
             device: Optional[torch.device] = None, progress: bool = True) -> Dict[str, Any]:
    """Evaluate ``model`` on ``dataset`` with the named protocols.

    Args:
        model: a pair backbone in eval mode.
        dataset: snippet samples (docs/explanation/architecture.md) holding frame t (offset 0) and a later frame.
        protocols: any of :data:`PROTOCOLS`.
        image_size: ``(h, w)`` the frames are brought to (``framing_mode`` crop or pad; never squashed).
        max_depth: the depth cap in the data set's units (None: no cap).
        batch_size, num_workers: of the streaming DataLoader.
        pose_method: one of :data:`~geoadapt.eval.pair_pose.POSE_METHODS` (docs/evaluation.md).
        clip_frames, clip_stride, seed, clip_methods, align_options: the pose clip protocol
            (:func:`~geoadapt.eval.pose_protocol.evaluate_clips`).
        device: where the model runs (default: the model's).
        progress: show a tqdm bar.

    Returns:
        ``{"protocols": {name: {"metrics", "per_sequence", "settings", ...}}, "settings": {...}}``.
    """
    from tqdm import tqdm

    for name in protocols:
        check_choice(name, "protocol", PROTOCOLS)
    if len(dataset) == 0:
        raise ValueError("the data set holds no samples: check its root and split")
    device = device or next(model.parameters()).device
    accumulators = _protocols(protocols, max_depth)
    centre, partner = _check_sample(dataset[0], accumulators)
    needs_poses = any(p.needs_poses for p in accumulators)
    # Where each frame can be fetched again (sample index, position in it): for the pose clips.
    locations: Dict[str, Dict[int, Tuple[int, int]]] = {}
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers)
    seen = 0
    for batch in tqdm(loader, desc="eval", unit="batch", disable=not progress):
        images = batch["images"][:, [centre, partner]]
        model_images, framing = fit_images(images, image_size, framing_mode)
        prediction = predict_pairs(model, model_images.to(device), poses=needs_poses, pose_method=pose_method)
        frame_index = batch["frame_index"][:, [centre, partner]]
        sequences = list(batch["sequence"])
        for k, name in enumerate(sequences):
            frames = locations.setdefault(name, {})
            frames.setdefault(int(frame_index[k, 0]), (seen + k, centre))
            frames.setdefault(int(frame_index[k, 1]), (seen + k, partner))
        seen += len(sequences)
        pair_batch = PairBatch(sequence=sequences, frame_index=frame_index, framing=framing,
                               depth=batch["depth"][:, centre] if "depth" in batch else None,
                               K=batch["K"][:, centre] if "K" in batch else None,
                               world_from_cam=batch["world_from_cam"][:, [centre, partner]]
                               if "world_from_cam" in batch else None)
        for accumulator in accumulators:
            accumulator.update(prediction, pair_batch)
    results = {accumulator.name: accumulator.result() for accumulator in accumulators}
    if "pose" in results and clip_frames:
        def load_frames(name: str, frames: Sequence[int]):
            images, poses = [], []
            for frame in frames:
                index, position = locations[name][frame]
                sample = dataset[index]
                images.append(sample["images"][position])
                poses.append(sample["world_from_cam"][position])
            return torch.stack(images), torch.stack(poses)

        results["pose"]["clips"] = evaluate_clips(
            model, load_frames, {name: list(frames) for name, frames in locations.items()}, image_size=image_size,
            framing_mode=framing_mode, num_frames=clip_frames, stride=clip_stride, seed=seed, methods=clip_methods,
            pose_method=pose_method, batch_size=batch_size, device=device, align_options=align_options)
    settings = {"image_size": list(image_size), "framing": framing_mode, "pair": "(t, t+1)",
                "pose_method": pose_method, "seed": seed, "num_pairs": seen, "sequences": sorted(locations)}
    return {"protocols": results, "settings": settings}
