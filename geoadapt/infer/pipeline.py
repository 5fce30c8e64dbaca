"""Inference on a recording: per-frame depth, confidence and intrinsics, a chained trajectory and a fused cloud.

Every frame t is view 0 of the pair (t, t+1); the last frame, which has no successor, is view 0 of the pair
(N-1, N-2), so it gets a prediction too. Frames are brought to the model's input by a uniform resize and a centre
crop or pad (never squashed); depth and confidence are written back at the frame's own resolution (NaN where the
model saw no pixel). Poses chain the pairs' relative poses with their scales linked through the shared frame's
median depth; the fused cloud puts each frame's (subsampled) points into that one scale and world frame.

Output folder::

    depth/<frame>.npy  depth/<frame>.png  conf/<frame>.npy   per frame, at the frame's resolution
    records/<frame>.npz                                      what the final assembly needs (resume marker)
    intrinsics.json  poses_tum.txt  cloud.ply  trajectory.png  run.json

Resuming: a frame whose record exists is not predicted again (the recording is still decoded in order); the
assembly always runs on all records. ``run.json`` records the settings, and a folder made with others is refused.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Tuple

import numpy as np
import torch

from ..predict import (Framing, PairPrediction, chain_pair_poses, fit_images, pair_record, pair_scales, plan_framing,
                       predict_pairs)
from ..files import atomic_target, naming_full_disk
from ..geometry import depth_to_points
from .frames import FrameSource
from .writers import PlyWriter, write_depth_png, write_json_atomic, write_trajectory_plot, write_tum

__all__ = ["run_inference", "frame_pairs", "FrameWriter", "intrinsics_summary", "save_npz_atomic",
           "check_run_settings"]


def frame_pairs(frames: Iterator[np.ndarray], count: int) -> Iterator[Tuple[int, np.ndarray, np.ndarray]]:
    """``(t, frame t, partner)`` for every frame: the partner is frame t+1, and frame N-2 for the last frame."""
    frames = iter(frames)
    previous, current = None, next(frames)
    for t in range(count):
        following = next(frames) if t + 1 < count else None
        yield t, current, following if following is not None else previous
        previous, current = current, following


def _to_tensor(image: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float()


def save_npz_atomic(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez`` through :func:`~geoadapt.files.atomic_target`, so a stopped run never leaves half a record."""
    with atomic_target(path) as temporary, open(temporary, "wb") as stream:
        np.savez(stream, **arrays)


class FrameWriter:
    """Writes per-frame depth and confidence at the frame's resolution, and samples each frame's cloud points."""

    def __init__(self, out: Path, framing: Framing, calibration: Optional[np.ndarray], points_per_frame: int) -> None:
        self.out, self.framing = out, framing
        height, width = framing.target
        self.stride = max(1, math.ceil(math.sqrt(height * width / points_per_frame)))
        self.keep = framing.input_mask()[::self.stride, ::self.stride]
        self.calibration = None if calibration is None else torch.as_tensor(
            framing.adjust_intrinsics(torch.as_tensor(calibration)), dtype=torch.float32)
        for folder in ("depth", "conf", "records"):
            (out / folder).mkdir(parents=True, exist_ok=True)

    def write_maps(self, names: List[str], depth: torch.Tensor, conf: torch.Tensor) -> None:
        """Write ``depth`` and ``conf`` ``[B, h, w]`` (model input grid) as .npy (NaN where unseen) and a .png."""
        depth, seen = self.framing.to_source(depth[:, None].cpu().float())
        conf, _ = self.framing.to_source(conf[:, None].cpu().float())
        for k, name in enumerate(names):
            depth_k = depth[k, 0].numpy().astype(np.float32)
            depth_k[~seen[k].numpy()] = np.nan
            conf_k = conf[k, 0].numpy().astype(np.float32)
            conf_k[~seen[k].numpy()] = np.nan
            np.save(self.out / "depth" / f"{name}.npy", depth_k)
            np.save(self.out / "conf" / f"{name}.npy", conf_k)
            write_depth_png(self.out / "depth" / f"{name}.png", depth_k, valid=seen[k].numpy())

    def cloud_sample(self, image: torch.Tensor, points: torch.Tensor, conf: torch.Tensor) -> Dict[str, np.ndarray]:
        """The regular-grid sample of one frame that enters the cloud: ``image [3, h, w]``, ``points [h, w, 3]``,
        ``conf [h, w]`` -> ``{"points" [n, 3], "conf" [n], "colours" [n, 3] uint8}`` on the shown pixels."""
        sub = (slice(None, None, self.stride),) * 2
        colours = (image.cpu().permute(1, 2, 0)[sub][self.keep] * 255).round().to(torch.uint8)
        return {"points": points.cpu()[sub][self.keep].numpy().astype(np.float32),
                "conf": conf.cpu()[sub][self.keep].numpy().astype(np.float32), "colours": colours.numpy()}

    def write(self, names: List[str], partners: List[int], inputs: torch.Tensor, prediction: PairPrediction) -> None:
        """Write one batch of pairs: maps, and the records the trajectory chaining and the cloud need."""
        self.write_maps(names, prediction.depth, prediction.conf)
        if self.calibration is None:
            points = prediction.points.cpu()
        else:
            points = depth_to_points(prediction.depth.cpu(), self.calibration.expand(len(names), 3, 3))
        for k, name in enumerate(names):
            chain = pair_record(prediction, k, (0, partners[k]))
            save_npz_atomic(self.out / "records" / f"{name}.npz",
                            partner=np.int64(partners[k]), focal=np.float64(prediction.focal[k]),
                            pose=chain["pose"].numpy(), own_median=np.float64(chain["own_median"]),
                            next_median=np.float64(chain["next_median"]),
                            **self.cloud_sample(inputs[k, 0], points[k], prediction.conf[k]))


def intrinsics_summary(framing: Framing, frame_size: Tuple[int, int], names: List[str], focals: List[float],
                       calibration: Optional[np.ndarray], estimator: str) -> Dict[str, Any]:
    """What intrinsics.json holds: per frame its focal at the model input and its K at the frame's resolution."""
    height, width = framing.target
    frames = []
    for name, focal in zip(names, focals):
        K_input = torch.tensor([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1]], dtype=torch.float64)
        frames.append({"name": name, "focal_input_px": float(focal),
                       "K_frame": framing.intrinsics_to_source(K_input).tolist()})
    return {"input_size": [height, width], "frame_size": list(frame_size),
            "framing": {"scale": framing.scale, "offset": list(framing.offset)}, "estimator": estimator,
            "calibration_K": None if calibration is None else np.asarray(calibration).tolist(), "frames": frames}


def check_run_settings(out: Path, settings: Dict[str, Any]) -> None:
    path = out / "run.json"
    if path.is_file():
        previous = json.loads(path.read_text())
        differing = [key for key in settings if previous.get(key) != settings[key]]
        if differing:
            raise ValueError(f"output folder {out} holds results of another run (differs in "
                             f"{', '.join(differing)}: {[previous.get(k) for k in differing]} vs "
                             f"{[settings[k] for k in differing]}); use another --out or delete it")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, settings)


def _kept(record, min_conf: float) -> np.ndarray:
    """Which of a record's points enter the cloud: finite, confidence at least ``min_conf``."""
    return np.isfinite(record["points"]).all(-1) & (record["conf"] >= min_conf)


def _assemble(out: Path, source: FrameSource, framing: Framing, calibration: Optional[np.ndarray],
              min_conf: float) -> Dict[str, Any]:
    record_paths = [out / "records" / f"{name}.npz" for name in source.names]
    # Pass 1: the small per-frame numbers (poses, scale links, focal, kept-point counts); pass 2 streams the cloud.
    records = []
    for path in record_paths:
        with np.load(path) as record:
            kept = int(_kept(record, min_conf).sum())
            records.append({key: record[key] for key in ("pose", "own_median", "next_median", "focal")})
            records[-1]["kept"] = kept
    count = len(records)
    links = [(records[k - 1]["next_median"], records[k]["own_median"]) for k in range(1, count - 1)]
    world_from_cam = chain_pair_poses([torch.from_numpy(r["pose"]) for r in records[:count - 1]], links).numpy()
    scales = pair_scales(links)
    # The last frame is view 0 of its own pair (N-1, N-2): link it through pair N-2's view of it.
    scales.append(scales[-1] * pair_scales([(records[-2]["next_median"], records[-1]["own_median"])])[1])
    total = sum(record["kept"] for record in records)
    with PlyWriter(out / "cloud.ply", total, colors=True) as ply:
        for path, pose, scale in zip(record_paths, world_from_cam, scales):
            with np.load(path) as record:
                keep = _kept(record, min_conf)
                points = scale * record["points"][keep].astype(np.float64)
                ply.add(points @ pose[:3, :3].T + pose[:3, 3], record["colours"][keep])
    timestamps = [t / source.fps for t in range(count)] if source.fps else list(range(count))
    write_tum(out / "poses_tum.txt", timestamps, world_from_cam)
    write_trajectory_plot(out / "trajectory.png", world_from_cam[:, :3, 3], title=f"{source.path.name}: camera path")
    intrinsics = intrinsics_summary(
        framing, source.size, source.names, [float(record["focal"]) for record in records], calibration,
        "weiszfeld focal of the model's view-0 point map, principal point at the centre")
    write_json_atomic(out / "intrinsics.json", intrinsics)
    return {"frames": count, "points": total}


def run_inference(model: torch.nn.Module, source: FrameSource, out: Path, *, image_size: Tuple[int, int],
                  framing_mode: str = "crop", calibration: Optional[np.ndarray] = None, batch_size: int = 4,
                  pose_method: str = "procrustes", points_per_frame: int = 4096, min_conf: float = 0.0,
                  device: Optional[torch.device] = None, progress: bool = True,
                  description: str = "") -> Dict[str, Any]:
    """Predict every frame of ``source`` and write the outputs listed in the module docstring into ``out``.

    Args:
        model: a pair backbone in eval mode.
        source: the opened frames (:func:`geoadapt.infer.frames.open_frames`).
        out: the output folder (resumed if it holds records of the same settings).
        image_size: model input ``(h, w)``; framing_mode: ``"crop"`` or ``"pad"``.
        calibration: ``K [3, 3]`` at the frames' resolution; the cloud then unprojects depth with it.
        batch_size: pairs per forward pass.
        pose_method: pair-pose method (``procrustes`` or ``pnp``).
        points_per_frame: about how many points each frame adds to the cloud (regular-grid subsampling).
        min_conf: points with a lower confidence stay out of the cloud.
        description: the model's description, recorded in ``run.json``.

    Returns:
        ``{"frames": N, "points": number of points in cloud.ply, "predicted": frames predicted in this call}``.
    """
    from tqdm import tqdm

    out = Path(out)
    device = device or next(model.parameters()).device
    framing = plan_framing(source.size, tuple(image_size), framing_mode)
    check_run_settings(out, {"input": str(source.path), "frames": len(source), "image_size": list(image_size),
                              "framing": framing_mode, "pose_method": pose_method, "model": description,
                              "points_per_frame": points_per_frame,
                              "calibration": None if calibration is None else np.asarray(calibration).tolist()})
    writer = FrameWriter(out, framing, calibration, points_per_frame)
    done = {name for name in source.names if (out / "records" / f"{name}.npz").is_file()}
    pending: List[Tuple[int, np.ndarray, np.ndarray]] = []
    predicted = 0

    def flush() -> None:
        nonlocal predicted
        images = torch.stack([torch.stack([_to_tensor(a), _to_tensor(b)]) for _, a, b in pending])
        inputs = fit_images(images, tuple(image_size), framing_mode)[0]
        prediction = predict_pairs(model, inputs.to(device), poses=True, pose_method=pose_method)
        count = len(source)
        names = [source.names[t] for t, _, _ in pending]
        with naming_full_disk(f"the outputs of frame(s) {names[0]}..{names[-1]} in {out}"):
            writer.write(names, [t + 1 if t + 1 < count else t - 1 for t, _, _ in pending], inputs, prediction)
        predicted += len(pending)
        pending.clear()

    bar = tqdm(total=len(source), desc="infer", unit="frame", disable=not progress, initial=len(done))
    for t, frame, partner in frame_pairs(iter(source), len(source)):
        if source.names[t] in done:
            continue
        pending.append((t, frame, partner))
        if len(pending) == batch_size:
            count = len(pending)
            flush()
            bar.update(count)
    if pending:
        count = len(pending)
        flush()
        bar.update(count)
    bar.close()
    with naming_full_disk(f"the cloud, poses and intrinsics in {out} (every frame's outputs are written)"):
        summary = _assemble(out, source, framing, calibration, min_conf)
    summary["predicted"] = predicted
    return summary
