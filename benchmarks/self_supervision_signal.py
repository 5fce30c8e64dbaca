"""Can the self-supervised signal teach the model? Measured on the ablation's training sequences (S1-S3).

1. The objective's photometric error (eq. 4) of reconstructing frame t from frame t+1 for every combination of
   depth (ground truth, or the model's normalised z), intrinsics (the true K, or the Weiszfeld focal of the model's
   point map, as the objective warps) and pose (true, or identity): what the loss can tell apart at all.
2. The model's Weiszfeld focal against the true one, per sequence.
3. The motion that direct photometric alignment (the objective's ``pose_alignment_steps``) fits with the model's
   depth and focal, from the identity and from the point maps' own pose (``pose_alignment_start``), against the
   true one (rotation angle, the angle of the rotation error, translation length in the units of the normalised
   point maps, direction cosines).
4. The motion the model's own point maps give (similarity Procrustes of the two passes, the evaluation's pair
   pose) against the true one: what the pose protocol measures.
5. With ``--run RUN`` (a ColonAdapter training folder: recipe.yaml, checkpoint.pt, adapters.safetensors): the same
   for the adapted model, its pose net's motion against the true one, and its flow net's flow against the true
   (rigid) flow: the end-point error next to that of a zero flow.

    python benchmarks/self_supervision_signal.py --run runs/colon_synth/full/run

The poses and depths are the renderer's; translation is compared after dividing by the mean distance of the true
points of frame t, the normalisation the objective applies to the predicted point maps ('avg_dis').
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Tuple

import numpy as np
import torch

import geoadapt
from geoadapt.data import SnippetDataset
from geoadapt.data.simcol import read_simcol
from geoadapt.demo import DEMO_SEQUENCES, DEMO_TRAIN, render_demo_data
from geoadapt.eval.loading import load_model
from geoadapt.predict.pair_pose import relative_pose_from_pair
from geoadapt.geometry import estimate_focal, intrinsics_from_focal, matrix_to_axis_angle, rigid_flow, se3_inverse
from geoadapt.plugins.affiliation.registration import register
from geoadapt.plugins.affiliation.pose_alignment import align_pose_photometric
from geoadapt.plugins.objectives import ColonAdapterConfig
from geoadapt.plugins.losses.geometry import shared_scale_normalisation, valid_points
from geoadapt.plugins.losses.photometric import photometric_loss
from geoadapt.plugins.losses.supervised import ground_truth_points
from geoadapt.recipe import build_objective
from geoadapt.train.checkpoint import load_checkpoint

from docs_block import add_write_docs_argument, written_to_docs

IMAGE_SIZE = (128, 128)
# The alignment schedule the benchmark runs the objective with: coarse then fine, enough for the short runs here.
ALIGNMENT_STEPS = (30, 15)


def true_distance(sample: Dict[str, torch.Tensor]) -> torch.Tensor:
    """Mean distance of both frames' true points in frame t's camera, where valid as the objective counts them: the
    scale by which the objective normalises the forward pass's point maps (``shared_scale_normalisation``)."""
    points, valid = ground_truth_points(sample["depth"][None], sample["K"][None].float(),
                                        sample["world_from_cam"][None])
    valid &= valid_points(points, ColonAdapterConfig().max_depth)
    return points.norm(dim=-1)[valid].mean()


def true_motion(sample: Dict[str, torch.Tensor]) -> torch.Tensor:
    """``[4, 4]`` frame t+1 from frame t, translation in units of :func:`true_distance`."""
    motion = se3_inverse(sample["world_from_cam"][1]) @ sample["world_from_cam"][0]
    motion[:3, 3] /= true_distance(sample)
    return motion


class PairGeometry(NamedTuple):
    """What one model pass on a pair (both orders) gives the tables, normalised as the objective normalises."""

    depth: torch.Tensor          # [1, H, W] frame t's own z, clamped for warping
    focal: torch.Tensor          # [1] its Weiszfeld focal
    pointmap_pose: torch.Tensor  # [1, 4, 4] Procrustes frame t+1 from frame t, translation / the depth's scale


def model_geometry(model: torch.nn.Module, images: torch.Tensor) -> PairGeometry:
    """The :class:`PairGeometry` of the pair ``images [2, 3, H, W]``: frame t's own point map normalised, clamped and
    estimated as the objective does with its default settings, and the pair pose of the pose protocol."""
    config = ColonAdapterConfig()
    with torch.no_grad():
        forward, reverse = model.forward_both_orders(images[None])
    points, _, factor = shared_scale_normalisation(forward.points.float(), reverse.points.float(),
                                                   valid_points(forward.points, config.max_depth))
    own = points[:, 0]
    pose, _ = relative_pose_from_pair(forward, reverse)
    pose[:, :3, 3] /= factor[:, None]  # the depth's normalisation, as true_motion's
    return PairGeometry(depth=own[..., 2].clamp(config.min_warp_depth, config.max_warp_depth),
                        focal=estimate_focal(own, iters=config.focal_iterations, min_focal=config.min_focal),
                        pointmap_pose=pose)


def model_geometries(model: torch.nn.Module, dataset: SnippetDataset) -> List[PairGeometry]:
    """:func:`model_geometry` of every pair of ``dataset``, in order (one model pass each, shared by the tables)."""
    return [model_geometry(model, dataset[index]["images"].float()) for index in range(len(dataset))]


def photometric_table(dataset: SnippetDataset, geometries: List[PairGeometry]) -> Dict[str, float]:
    """Mean photometric error for each (depth, intrinsics, pose) combination over ``dataset``'s pairs, the model's
    depth and focal taken from ``geometries`` (:func:`model_geometries`)."""
    errors: Dict[str, List[float]] = {}
    for index, (model_z, focal, _) in enumerate(geometries):
        sample = dataset[index]
        images, true_K, motion = sample["images"].float(), sample["K"][0:1].float(), true_motion(sample)
        depths = {"true depth": sample["depth"][0:1] / true_distance(sample), "model depth": model_z}
        intrinsics = {"true K": true_K, "model focal": intrinsics_from_focal(focal, *IMAGE_SIZE)}
        poses = {"true pose": motion, "identity pose": torch.eye(4)}
        for depth_name, depth in depths.items():
            for k_name, K in intrinsics.items():
                for pose_name, pose in poses.items():
                    loss, _ = photometric_loss(images[0:1], images[1:2], depth, K, pose[None])
                    errors.setdefault(f"{depth_name}, {k_name}, {pose_name}", []).append(float(loss))
    return {name: float(np.mean(values)) for name, values in errors.items()}


def focal_table(dataset: SnippetDataset, geometries: List[PairGeometry]) -> Dict[str, Dict[str, float]]:
    """Per sequence: the true focal and the mean Weiszfeld focal of the model from ``geometries`` (pixels at the
    input size)."""
    focals: Dict[str, Dict[str, List[float]]] = {}
    for index, (_, focal, _) in enumerate(geometries):
        sample = dataset[index]
        entry = focals.setdefault(sample["sequence"], {"true": [], "model": []})
        entry["true"].append(float(sample["K"][0, 0, 0]))
        entry["model"].append(float(focal))
    return {name: {kind: float(np.mean(values)) for kind, values in entry.items()} for name, entry in focals.items()}


def motion_table(predicted: torch.Tensor, dataset: SnippetDataset) -> Dict[str, float]:
    """``predicted [N, 4, 4]`` (frame t+1 from frame t of every pair of ``dataset``, in order) against the true
    motion: mean rotation angles and translation lengths, and mean direction cosines."""
    true = torch.stack([true_motion(dataset[index]) for index in range(len(dataset))])
    angles = [matrix_to_axis_angle(motion[:, :3, :3]) for motion in (predicted, true)]
    shifts = [motion[:, :3, 3] for motion in (predicted, true)]
    error = matrix_to_axis_angle(predicted[:, :3, :3].transpose(1, 2) @ true[:, :3, :3])
    rows = {"rotation_deg_predicted": angles[0].norm(dim=-1) * 180 / math.pi,
            "rotation_deg_true": angles[1].norm(dim=-1) * 180 / math.pi,
            "rotation_error_deg": error.norm(dim=-1) * 180 / math.pi,
            "rotation_cosine": torch.cosine_similarity(angles[0], angles[1], dim=-1),
            "translation_predicted": shifts[0].norm(dim=-1), "translation_true": shifts[1].norm(dim=-1),
            "translation_cosine": torch.cosine_similarity(shifts[0], shifts[1], dim=-1)}
    return {name: float(values.mean()) for name, values in rows.items()}


def pose_net_table(pose_net: torch.nn.Module, dataset: SnippetDataset, batch_size: int = 8) -> Dict[str, float]:
    """:func:`motion_table` of the pose net's motion (train mode, as the objective runs it)."""
    predicted = []
    for start in range(0, len(dataset), batch_size):
        chunk = [dataset[index] for index in range(start, min(start + batch_size, len(dataset)))]
        with torch.no_grad():
            predicted.append(pose_net(torch.stack([sample["images"][0] for sample in chunk]).float(),
                                      torch.stack([sample["images"][1] for sample in chunk]).float()))
    return motion_table(torch.cat(predicted), dataset)


def aligned_pose_table(dataset: SnippetDataset, geometries: List[PairGeometry],
                       steps: Tuple[int, ...] = ALIGNMENT_STEPS, from_point_maps: bool = False) -> Dict[str, float]:
    """:func:`motion_table` of the poses that photometric alignment (``pose_alignment_steps``) fits with the model's
    depth and focal of ``geometries``, from the identity (an untrained pose net's pose) or from the point maps'
    own pose (``pose_alignment_start=point_maps``)."""
    predicted = []
    for index, (depth, focal, pointmap_pose) in enumerate(geometries):
        images = dataset[index]["images"].float()
        start = pointmap_pose if from_point_maps else torch.eye(4)[None]
        predicted.append(align_pose_photometric(images[0:1], images[1:2], depth, intrinsics_from_focal(
            focal, *IMAGE_SIZE), start, steps=steps, lr=ColonAdapterConfig().pose_alignment_lr).source_from_target)
    return motion_table(torch.cat(predicted), dataset)


def pointmap_pose_table(dataset: SnippetDataset, geometries: List[PairGeometry]) -> Dict[str, float]:
    """:func:`motion_table` of the model's own pair poses of ``geometries`` (Procrustes of both passes, as the pose
    protocol), the translation in the units of the normalised point maps (as :func:`true_motion`'s)."""
    return motion_table(torch.cat([geometry.pointmap_pose for geometry in geometries]), dataset)


def flow_net_table(flow_net: torch.nn.Module, dataset: SnippetDataset) -> Dict[str, float]:
    """The flow net's flow on frame t's grid into frame t+1 against the true rigid flow (true depth, K and
    motion): mean end-point error (pixels) where the true flow lands inside frame t+1, the same for a zero flow
    (the true flow's mean length), and the share of pixels the net's occlusion mask keeps."""
    rows: Dict[str, List[float]] = {"flow_net_epe_px": [], "zero_flow_epe_px": [], "visible_fraction": []}
    for index in range(len(dataset)):
        sample = dataset[index]
        images = sample["images"].float()
        motion = se3_inverse(sample["world_from_cam"][1]) @ sample["world_from_cam"][0]
        true, valid = rigid_flow(sample["depth"][0:1].float(), sample["K"][0:1].float(), motion[None].float())
        with torch.no_grad():
            registration = register(flow_net, images[1:2], images[0:1], scales=1)
        error = (registration.flows[0] - true).norm(dim=1)
        rows["flow_net_epe_px"].append(float(error[valid].mean()))
        rows["zero_flow_epe_px"].append(float(true.norm(dim=1)[valid].mean()))
        rows["visible_fraction"].append(float(registration.visible[0].mean()))
    return {name: float(np.mean(values)) for name, values in rows.items()}


def load_run(run: Path):
    """``(adapted model, its ColonAdapterObjective)`` of a ColonAdapter training folder, the objective holding the
    trained pose and flow nets."""
    recipe_path = run / "recipe.yaml"
    model = load_model(recipe=recipe_path, adapters=run / "adapters.safetensors", device="cpu").model.eval()
    objective = build_objective(geoadapt.load_recipe(recipe_path))
    objective.load_state_dict(load_checkpoint(run / "checkpoint.pt")["objective"])
    return model, objective


def print_tables(title: str, model: torch.nn.Module, dataset: SnippetDataset,
                 objective: Optional[torch.nn.Module] = None) -> None:
    print(f"\n## {title}\n\n| depth, intrinsics, pose | photometric error |\n|---|---|")
    geometries = model_geometries(model, dataset)
    for name, value in photometric_table(dataset, geometries).items():
        print(f"| {name} | {value:.4f} |")
    print("\n| sequence | true focal (px) | model focal (px) |\n|---|---|---|")
    for name, entry in focal_table(dataset, geometries).items():
        print(f"| {name} | {entry['true']:.1f} | {entry['model']:.1f} |")
    motions = {f"photometric alignment {ALIGNMENT_STEPS} from the identity": aligned_pose_table(dataset, geometries),
               f"photometric alignment {ALIGNMENT_STEPS} from the point-map pose": aligned_pose_table(
                   dataset, geometries, from_point_maps=True),
               "point-map pose (Procrustes)": pointmap_pose_table(dataset, geometries)}
    if objective is not None:
        motions["pose net"] = pose_net_table(objective.pose_net.train(), dataset)
    for source, table in motions.items():
        print(f"\n| {source} vs true motion | value |\n|---|---|")
        for name, value in table.items():
            print(f"| {name} | {value:.4f} |")
    if objective is not None:
        print("\n| flow net vs true flow | value |\n|---|---|")
        for name, value in flow_net_table(objective.flow_net.eval(), dataset).items():
            print(f"| {name} | {value:.4f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, default=None, help="a ColonAdapter training folder to check as well")
    parser.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "geoadapt" / "demo_colon")
    parser.add_argument("--threads", type=int, default=1)
    add_write_docs_argument(parser, "self_supervision_signal")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(args.threads)
        root = render_demo_data(args.cache, DEMO_SEQUENCES, 24, IMAGE_SIZE[0], progress=False)
        dataset = SnippetDataset(read_simcol(root, list(DEMO_TRAIN)), offsets=(0, 1), size=IMAGE_SIZE)
        bundled = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()
        print_tables("bundled dust3r_mini", bundled, dataset)
        if args.run is not None:
            model, objective = load_run(args.run)
            print_tables(f"adapted: {args.run}", model, dataset, objective)


if __name__ == "__main__":
    main()
