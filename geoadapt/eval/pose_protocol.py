"""Pose protocols: whole sequences from chained pair poses (SfMLearner 5-frame snippets, Sim(3) ATE / RPE), and
MonST3R-style clips of a few sampled frames with poses from the pair chain and / or the global aligner.

Whole sequences (:class:`SequencePoseProtocol`): every pair (t, t+1) of the streaming pass gives
``cam_{t+1}_from_cam_t`` in its own scale (:func:`geoadapt.predict.relative_pose_from_pair`); consecutive
pairs are linked through the median depth of their shared frame and chained into one trajectory per sequence
(:func:`geoadapt.predict.chain_pair_poses`). Reported: ``ate_sfm5`` (SfMLearner's snippet error, as
AF-SfMLearner / EndoDAC report on SCARED), ``ate`` / ``rpe_trans`` / ``rpe_rot_deg`` after Umeyama Sim(3)
alignment (evo-equivalent), ``trans_dir_deg`` / ``auc30`` without alignment (per-pair translation-direction error,
and the AUC at 30 degrees of max(rotation, direction) error) and the SimCol3D challenge's medians ``simcol_ate`` / ``simcol_rte`` /
``simcol_rot_deg`` (:func:`~geoadapt.eval.metrics.simcol_pose_metrics`), each a mean over sequences.

Clips (:func:`evaluate_clips`): per sequence, ``num_frames`` frames ``stride`` apart from a random start drawn
with ``numpy.random.default_rng(seed + sequence position)`` (the seeds are reported); poses from the chained
pairs of the clip (``chain``) and from :func:`geoadapt.recon.global_align` on the complete pair graph
(``global``) and, for a multi-view backbone that predicts poses (π³,
VGGT), from one pass of the model on the whole clip (``multiview``: its own ``world_from_cam``, no pair chaining);
ATE, RPE-trans and RPE-rot after Sim(3) alignment, and the unaligned ``trans_dir_deg`` / ``auc30``.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from ..checks import check_choice
from ..predict import TRAJECTORY_METHODS, chain_records, fit_images, pair_record
from ..predict.trajectories import AlignmentFailure
from ..registry import PROTOCOLS
from .metrics import ate_sfm5, ate_sim3, pair_pose_errors, relative_poses, rpe, simcol_pose_metrics
from .protocol import PairBatch, PairPrediction, Protocol, metric_rows, summarise
from .settings import DEFAULT_CLIP_METHODS

__all__ = ["SequencePoseProtocol", "trajectory_metrics", "sample_clip", "evaluate_clips", "CLIP_METHODS"]

TRAJECTORY_KEYS = ("ate", "rpe_trans", "rpe_rot_deg", "trans_dir_deg", "auc30")
SEQUENCE_KEYS = TRAJECTORY_KEYS + ("ate_sfm5", "ate_sfm5_std", "simcol_ate", "simcol_rte", "simcol_rot_deg")
CLIP_METHODS = tuple(TRAJECTORY_METHODS)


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


@PROTOCOLS.register("pose")
class SequencePoseProtocol(Protocol):
    """Chains the pair poses of every sequence and scores the trajectories; then the clips (module docstring).

    Args:
        track_length: frames per SfMLearner snippet of ``ate_sfm5``.
        clips: what runs the clip protocol once the pass is over (``result()["clips"]``); None for no clips.
    """

    requires = ("world_from_cam",)
    needs_poses = True

    def __init__(self, track_length: int = 5, clips: Optional[Callable[[], Dict[str, Any]]] = None) -> None:
        self.track_length = track_length
        self.clips = clips
        self.records: Dict[str, Dict[int, Dict[str, Any]]] = defaultdict(dict)

    @classmethod
    def build(cls, context) -> "SequencePoseProtocol":
        """With the clips of ``context.settings`` (none when ``clip_frames`` is 0) on the frames of the pass."""
        settings = context.settings
        if not settings.clip_frames:
            return cls()
        return cls(clips=lambda: evaluate_clips(
            context.model, context.frames.load, context.frames.sequences(), image_size=settings.image_size,
            framing_mode=settings.framing_mode, num_frames=settings.clip_frames, stride=settings.clip_stride,
            seed=settings.seed, methods=settings.clip_methods, pose_method=settings.pose_method,
            batch_size=settings.batch_size, device=context.device, align_options=settings.align_options))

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
        result = {"metrics": {**summarise(list(per_sequence.values()), SEQUENCE_KEYS),
                              "num_sequences": len(per_sequence)},
                  "per_sequence": per_sequence,
                  "settings": {"track_length": self.track_length, "alignment": "Umeyama Sim(3) (ate, rpe); "
                               "first position + least-squares scale per snippet (ate_sfm5)"}}
        if self.clips is not None:
            result["clips"] = self.clips()
        return result

    @classmethod
    def summary_rows(cls, result: Dict[str, Any]) -> List[Tuple[str, Any]]:
        """The whole-sequence metrics, then the clips' as ``clip_<method>/<metric>``."""
        clips = metric_rows("clip_", result["clips"]["metrics"]) if "clips" in result else []
        return super().summary_rows(result) + clips

    @classmethod
    def report_lines(cls, name: str, result: Dict[str, Any]) -> List[str]:
        """The settings, then the clips' sampling and notes."""
        lines = super().report_lines(name, result)
        if "clips" in result:
            clip_settings = result["clips"]["settings"]
            lines.append(f"- {name} clips: {clip_settings['num_frames']} frames, stride {clip_settings['stride']}, "
                         f"seeds {clip_settings['seeds']}")
            lines += [f"- note: {note}" for note in result["clips"].get("notes", [])]
        return lines


def sample_clip(frames: Sequence[int], num_frames: int, stride: int, seed: int) -> List[int]:
    """``num_frames`` of the sorted ``frames``, ``stride`` apart, from a start drawn with ``seed`` (all of them,
    ``stride`` apart, when the sequence is shorter)."""
    frames = sorted(frames)
    span = (num_frames - 1) * stride + 1
    if len(frames) < span:
        return frames[::stride]
    start = int(np.random.default_rng(seed).integers(0, len(frames) - span + 1))
    return frames[start:start + span:stride]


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
        methods: any of :data:`CLIP_METHODS`: ``"chain"``, ``"global"`` (a failed alignment is a note, not an
            error), ``"multiview"`` (a backbone predicting ``world_from_cam``).
        pose_method: the pair-pose method of ``chain``.
        align_options: keyword arguments of :func:`geoadapt.recon.global_align`.
    """
    for method in methods:
        check_choice(method, "clip method", CLIP_METHODS)
    options = {"batch_size": batch_size, "pose_method": pose_method, "align_options": align_options or {}}
    rows: Dict[str, Dict[str, Dict[str, float]]] = defaultdict(dict)
    seeds, clips, notes = {}, {}, []
    for position, (name, frames) in enumerate(sorted(sequences.items())):
        seeds[name] = seed + position
        clip = sample_clip(frames, num_frames, stride, seeds[name])
        if len(clip) < 3:
            continue
        clips[name] = clip
        images, gt = load_frames(name, clip)
        images = fit_images(images, image_size, framing_mode)[0].to(device)
        for method in methods:
            try:
                pred = TRAJECTORY_METHODS[method](model, images, options)
            except AlignmentFailure as error:  # e.g. a disconnected graph from a degenerate model
                notes.append(f"{method}: {name} not evaluated, {error}")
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
