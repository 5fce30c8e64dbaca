"""Pose protocols: whole sequences from chained pair poses (SfMLearner 5-frame snippets, Sim(3) ATE / RPE), and
MonST3R-style clips of a few sampled frames with poses from the pair chain and / or the global aligner.

Whole sequences (:class:`SequencePoseProtocol`): every pair (t, t+1) of the streaming pass gives
``cam_{t+1}_from_cam_t`` in its own scale (:func:`geoadapt.eval.pair_pose.relative_pose_from_pair`); consecutive
pairs are linked through the median depth of their shared frame and chained into one trajectory per sequence
(:func:`~geoadapt.eval.pair_pose.chain_pair_poses`). Reported: ``ate_sfm5`` (SfMLearner's snippet error, as
AF-SfMLearner / EndoDAC report on SCARED), ``ate`` / ``rpe_trans`` / ``rpe_rot_deg`` after Umeyama Sim(3)
alignment (evo-equivalent), ``trans_dir_deg`` / ``auc30`` without alignment (per-pair translation-direction error,
and the AUC at 30 degrees of max(rotation, direction) error) and the SimCol3D challenge's medians ``simcol_ate`` / ``simcol_rte`` /
``simcol_rot_deg`` (:func:`~geoadapt.eval.metrics.simcol_pose_metrics`), each a mean over sequences.

Clips (:func:`evaluate_clips`): per sequence, ``num_frames`` frames ``stride`` apart from a random start drawn
with ``numpy.random.default_rng(seed + sequence position)`` (the seeds are reported); poses from the chained
pairs of the clip (``chain``) and from :func:`geoadapt.recon.global_align` on the complete pair graph
(``global``, when :mod:`geoadapt.recon` is installed) and, for a multi-view backbone that predicts poses (π³,
VGGT), from one pass of the model on the whole clip (``multiview``: its own ``world_from_cam``, no pair chaining);
ATE, RPE-trans and RPE-rot after Sim(3) alignment, and the unaligned ``trans_dir_deg`` / ``auc30``.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from ..checks import check_choice
from .framing import fit_images
from .metrics import ate_sfm5, ate_sim3, pair_pose_errors, relative_poses, rpe, simcol_pose_metrics
from .pair_pose import chain_pair_poses
from .pairs import PairPrediction, predict_pairs
from .protocol import PairBatch, Protocol, summarise

__all__ = ["SequencePoseProtocol", "trajectory_metrics", "sample_clip", "evaluate_clips", "chain_trajectory",
           "multiview_trajectory", "CLIP_METHODS", "DEFAULT_CLIP_METHODS"]

TRAJECTORY_KEYS = ("ate", "rpe_trans", "rpe_rot_deg", "trans_dir_deg", "auc30")
SEQUENCE_KEYS = TRAJECTORY_KEYS + ("ate_sfm5", "ate_sfm5_std", "simcol_ate", "simcol_rte", "simcol_rot_deg")
CLIP_METHODS = ("chain", "global", "multiview")
DEFAULT_CLIP_METHODS = ("chain", "global")


def trajectory_metrics(pred_world_from_cam: torch.Tensor, gt_world_from_cam: torch.Tensor) -> Dict[str, float]:
    """``ate``, ``rpe_trans`` and ``rpe_rot_deg`` (delta 1) after Sim(3) alignment, in the ground truth's units;
    ``trans_dir_deg`` and ``auc30``, the unaligned per-pair translation-direction error and the AUC at 30 degrees
    (:func:`~geoadapt.eval.metrics.pair_pose_errors`)."""
    errors = rpe(pred_world_from_cam, gt_world_from_cam, delta=1)
    pairs = pair_pose_errors(pred_world_from_cam, gt_world_from_cam, delta=1, max_threshold=30)
    return {"ate": ate_sim3(pred_world_from_cam, gt_world_from_cam), "rpe_trans": errors["trans"],
            "rpe_rot_deg": errors["rot_deg"], "trans_dir_deg": pairs["trans_dir_deg"], "auc30": pairs["auc"]}


def _segments(records: Dict[int, Dict[str, Any]]) -> List[List[Dict[str, Any]]]:
    """Runs of pairs where each pair's second frame is the next pair's first (a chainable trajectory)."""
    ordered = [records[key] for key in sorted(records)]
    runs: List[List[Dict[str, Any]]] = []
    for record in ordered:
        if runs and runs[-1][-1]["next"] == record["frame"]:
            runs[-1].append(record)
        else:
            runs.append([record])
    return runs


def chain_records(run: Sequence[Dict[str, Any]]) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
    """``(pred world_from_cam [K+1, 4, 4], gt world_from_cam [K+1, 4, 4] or None)`` of a run of K pair records."""
    links = [(previous["next_median"], current["own_median"]) for previous, current in zip(run[:-1], run[1:])]
    pred = chain_pair_poses([record["pose"] for record in run], links)
    if run[0].get("gt") is None:
        return pred, None
    gt = torch.stack([record["gt"][0] for record in run] + [run[-1]["gt"][1]])
    return pred, gt


def pair_record(prediction: PairPrediction, index: int, frames: Tuple[int, int],
                gt: Optional[torch.Tensor] = None) -> Dict[str, Any]:
    """What chaining keeps of one pair: its pose, the two median depths that link scales, and its GT poses."""
    return {"frame": frames[0], "next": frames[1], "pose": prediction.cam1_from_cam0[index].double().cpu(),
            "own_median": float(prediction.depth[index].median()),
            "next_median": float(prediction.next_depth[index].median()),
            "gt": None if gt is None else gt.double().cpu()}


class SequencePoseProtocol(Protocol):
    """Chains the pair poses of every sequence and scores the trajectories (module docstring)."""

    name = "pose"
    requires = ("world_from_cam",)
    needs_poses = True

    def __init__(self, track_length: int = 5) -> None:
        self.track_length = track_length
        self.records: Dict[str, Dict[int, Dict[str, Any]]] = defaultdict(dict)

    def update(self, prediction: PairPrediction, batch: PairBatch) -> None:
        for index, name in enumerate(batch.sequence):
            frames = tuple(int(f) for f in batch.frame_index[index])
            self.records[name][frames[0]] = pair_record(prediction, index, frames, batch.world_from_cam[index])

    def trajectories(self) -> Dict[str, List[Tuple[torch.Tensor, torch.Tensor]]]:
        """Per sequence, the chained ``(pred, gt)`` trajectories of its chainable runs."""
        return {name: [chain_records(run) for run in _segments(records)] for name, records in self.records.items()}

    def result(self) -> Dict[str, Any]:
        per_sequence = {}
        for name, runs in sorted(self.trajectories().items()):
            rows = []
            for pred, gt in runs:
                if len(pred) < 3:
                    continue
                pred_rel, gt_rel = relative_poses(pred), relative_poses(gt)
                snippets = ate_sfm5(pred_rel, gt_rel, self.track_length)
                challenge = simcol_pose_metrics(pred_rel, gt_rel)
                rows.append({**trajectory_metrics(pred, gt), "ate_sfm5": snippets["mean"],
                             "ate_sfm5_std": snippets["std"], "simcol_ate": challenge["ate"],
                             "simcol_rte": challenge["rte"], "simcol_rot_deg": challenge["rot_deg"],
                             "num_frames": len(pred)})
            if rows:
                per_sequence[name] = {**summarise(rows, SEQUENCE_KEYS),
                                      "num_frames": sum(row["num_frames"] for row in rows)}
        if not per_sequence:
            raise ValueError("pose protocol: no sequence had 3 consecutive frames to chain")
        keys = SEQUENCE_KEYS
        return {"metrics": {**summarise(list(per_sequence.values()), keys), "num_sequences": len(per_sequence)},
                "per_sequence": per_sequence,
                "settings": {"track_length": self.track_length, "alignment": "Umeyama Sim(3) (ate, rpe); "
                             "first position + least-squares scale per snippet (ate_sfm5)"}}


def sample_clip(frames: Sequence[int], num_frames: int, stride: int, seed: int) -> List[int]:
    """``num_frames`` of the sorted ``frames``, ``stride`` apart, from a start drawn with ``seed`` (all of them,
    ``stride`` apart, when the sequence is shorter)."""
    frames = sorted(frames)
    span = (num_frames - 1) * stride + 1
    if len(frames) < span:
        return frames[::stride]
    start = int(np.random.default_rng(seed).integers(0, len(frames) - span + 1))
    return frames[start:start + span:stride]


def _global_trajectory(model, images: torch.Tensor, batch_size: int, align_options: Dict[str, Any]) -> torch.Tensor:
    from ..recon import global_align

    count = len(images)
    pairs = [(i, j) for i in range(count) for j in range(i + 1, count)]
    edges = []
    with torch.no_grad():
        for start in range(0, len(pairs), batch_size):
            chunk = pairs[start:start + batch_size]
            stacked = torch.stack([torch.stack([images[i], images[j]]) for i, j in chunk])
            forward, reverse = model.forward_both_orders(stacked)
            for k, (i, j) in enumerate(chunk):
                edges.append({"i": i, "j": j, "pts_i": forward.points[k, 0].float(),
                              "pts_j": forward.points[k, 1].float(), "conf_i": forward.conf[k, 0].float(),
                              "conf_j": forward.conf[k, 1].float()})
                edges.append({"i": j, "j": i, "pts_i": reverse.points[k, 0].float(),
                              "pts_j": reverse.points[k, 1].float(), "conf_i": reverse.conf[k, 0].float(),
                              "conf_j": reverse.conf[k, 1].float()})
    with torch.enable_grad():
        scene = global_align(edges, **align_options)
    return scene.world_from_cam.detach().double().cpu()


def multiview_trajectory(model, images: torch.Tensor) -> torch.Tensor:
    """``world_from_cam [N, 4, 4]`` of frames ``images [N, 3, H, W]`` from one pass of a multi-view model on all of
    them (world = frame 0, the model's own scale)."""
    try:
        with torch.no_grad():
            output = model(images[None])
    except ValueError as error:  # a pair model refuses N views
        raise ValueError(f"clip method 'multiview' runs the model on all {len(images)} frames of a clip at once, "
                         f"which {type(model).__name__} refuses: {error}") from None
    if output.world_from_cam is None:
        raise ValueError(f"clip method 'multiview' needs a backbone that predicts poses for every view "
                         f"(GeometryOutput.world_from_cam: π³, VGGT); {type(model).__name__} gives none")
    return output.world_from_cam[0].detach().double().cpu()


def chain_trajectory(model, images: torch.Tensor, batch_size: int, pose_method: str) -> torch.Tensor:
    """``world_from_cam [N, 4, 4]`` of frames ``images [N, 3, H, W]`` from the model's consecutive pair poses,
    chained with linked pair scales (world = frame 0)."""
    records = []
    for start in range(0, len(images) - 1, batch_size):
        stop = min(start + batch_size, len(images) - 1)
        pairs = torch.stack([images[start:stop], images[start + 1:stop + 1]], dim=1)
        prediction = predict_pairs(model, pairs, poses=True, pose_method=pose_method)
        records += [pair_record(prediction, k, (start + k, start + k + 1)) for k in range(stop - start)]
    return chain_records(records)[0]


def evaluate_clips(model, load_frames: Callable[[str, Sequence[int]], Tuple[torch.Tensor, torch.Tensor]],
                   sequences: Dict[str, Sequence[int]], *, image_size: Tuple[int, int], framing_mode: str = "crop",
                   num_frames: int = 10, stride: int = 1, seed: int = 0,
                   methods: Sequence[str] = DEFAULT_CLIP_METHODS,
                   pose_method: str = "procrustes", batch_size: int = 4, device: Optional[torch.device] = None,
                   align_options: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """The MonST3R-style clip protocol (module docstring).

    Args:
        model: the pair backbone.
        load_frames: ``(sequence, frame indices) -> (images [n, 3, H, W] in [0, 1], world_from_cam [n, 4, 4])``.
        sequences: the frame indices available per sequence.
        image_size: the model's input size; framing_mode: ``"crop"`` or ``"pad"``.
        num_frames, stride, seed: the clip sampling.
        methods: any of :data:`CLIP_METHODS`: ``"chain"``, ``"global"`` (skipped with a note when
            :mod:`geoadapt.recon` is missing), ``"multiview"`` (a backbone predicting ``world_from_cam``).
        pose_method: the pair-pose method of ``chain``.
        align_options: keyword arguments of :func:`geoadapt.recon.global_align`.
    """
    notes = []
    methods = list(methods)
    for method in methods:
        check_choice(method, "clip method", CLIP_METHODS)
    if "global" in methods:
        try:
            import geoadapt.recon  # noqa: F401
        except ImportError:
            methods.remove("global")
            notes.append("global: geoadapt.recon is not installed; only chained pair poses were evaluated")
    rows: Dict[str, Dict[str, Dict[str, float]]] = defaultdict(dict)
    seeds, clips = {}, {}
    for position, (name, frames) in enumerate(sorted(sequences.items())):
        seeds[name] = seed + position
        clip = sample_clip(frames, num_frames, stride, seeds[name])
        if len(clip) < 3:
            continue
        clips[name] = clip
        images, gt = load_frames(name, clip)
        images = fit_images(images, image_size, framing_mode)[0].to(device)
        for method in methods:
            if method == "chain":
                pred = chain_trajectory(model, images, batch_size, pose_method)
            elif method == "multiview":
                pred = multiview_trajectory(model, images)
            else:
                try:
                    pred = _global_trajectory(model, images, batch_size, align_options or {})
                except (ValueError, RuntimeError) as error:  # e.g. a disconnected graph from a degenerate model
                    notes.append(f"global: {name} not evaluated, global_align failed: {error}")
                    continue
            rows[method][name] = trajectory_metrics(pred, gt.double())
    if not clips:
        raise ValueError("pose clip protocol: no sequence has 3 frames to sample")
    return {"metrics": {method: {**summarise(list(per.values()), TRAJECTORY_KEYS), "num_sequences": len(per)}
                        for method, per in rows.items()},
            "per_sequence": {method: dict(sorted(per.items())) for method, per in rows.items()},
            "settings": {"num_frames": num_frames, "stride": stride, "seeds": seeds, "clips": clips,
                         "pair_pose_method": pose_method, "global_align": align_options or {}},
            "notes": notes}
