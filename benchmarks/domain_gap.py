"""The domain gap of the bundled ``dust3r_mini``: depth protocol on held-out generic scenes vs synthetic colon,
each beside a constant-depth baseline (what a model that knows nothing scores after median scaling), and the
model's confidence on each (a confidence stuck at its floor C = 1 makes the confidence-weighted losses inert).
With ``--pose-scenes`` (held-out scenes of 3 or more views, so that pair poses chain), also the pose protocol in
both domains with both pair-pose methods, beside what a model that predicts no motion scores as its rotation error,
and the cross-view check: how far the second view's point map is from its truth in the first view's frame (what
pretraining asked of it), and from its points in its own frame (a model that ignores the motion), beside the error
that the true depth with no motion makes in the first view's frame.

    geoadapt data synth-scenes runs/pretrain_data/scenes_heldout --scenes 40 --views 2 --size 128 --seed 100000
    geoadapt data synth-scenes runs/pretrain_data/scenes_heldout_views6 --scenes 20 --views 6 --size 128 \
        --seed 200000
    geoadapt data synth-colon runs/colon_test --sequences 2 --frames 24 --size 128 --seed 2001
    python benchmarks/domain_gap.py --scenes runs/pretrain_data/scenes_heldout --colon runs/colon_test \
        --pose-scenes runs/pretrain_data/scenes_heldout_views6

The training scenes used seeds 0-4999, so seeds from 100000 are held out; the colon sequences are the demo's test
sequences S4, S5 (seeds 2001, 2002).
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import torch

import geoadapt
from geoadapt.eval.baselines import ConstantDepth, no_motion_rotation_error
from geoadapt.eval.evaluate import dataset_depth_cap, evaluate, open_eval_dataset
from geoadapt.eval.loading import load_model
from geoadapt.plugins.losses.regression import regr3d_loss
from geoadapt.plugins.losses.supervised import ground_truth_points

from docs_block import add_write_docs_argument, written_to_docs

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1")
POSE_METRICS = ("rpe_rot_deg", "trans_dir_deg", "auc30", "ate")
PAIR_POSE_METHODS = ("procrustes", "pnp")  # every pair model has them; 'model' / 'matching' need π³, VGGT or MASt3R
IN_FIRST_FRAME, IN_OWN_FRAME = "in view 1's frame", "in its own frame"  # the keys of cross_view_errors


def confidence_stats(model: torch.nn.Module, dataset) -> dict:
    """Mean log C and the fraction of pixels with C > 1.1 of the first view's confidence, over every sample."""
    log_confidence, above = [], []
    with torch.no_grad():
        for index in range(len(dataset)):
            confidence = model(dataset[index]["images"][None]).conf[:, 0]
            log_confidence.append(confidence.log().mean().item())
            above.append((confidence > 1.1).double().mean().item())
    return {"mean_log_conf": sum(log_confidence) / len(log_confidence), "conf_above_1.1": sum(above) / len(above)}


def cross_view_errors(points: torch.Tensor, sample: dict) -> dict:
    """View 2's normalised 3D error (DUSt3R's ``regr3d``) against its truth in view 1's frame and in its own frame.

    Args:
        points: ``[1, 2, H, W, 3]`` the model's point maps of the pair.
        sample: the pair's ``depth [2, H, W]``, ``K [2, 3, 3]`` and ``world_from_cam [2, 4, 4]``.

    Returns:
        ``{IN_FIRST_FRAME: float, IN_OWN_FRAME: float}``; the second is the smaller for a model that predicts the
        second view as if the camera had not moved.
    """
    depth, K, world_from_cam = sample["depth"][None], sample["K"][None], sample["world_from_cam"][None]
    errors = {}
    no_motion = torch.eye(4, dtype=world_from_cam.dtype).expand_as(world_from_cam)
    for name, poses in ((IN_FIRST_FRAME, world_from_cam), (IN_OWN_FRAME, no_motion)):
        truth, valid = ground_truth_points(depth, K, poses)
        errors[name] = float(regr3d_loss(points.to(truth.dtype), truth, valid)[1]["regr3d_2"])
    return errors


def cross_view_table(model: torch.nn.Module, dataset) -> dict:
    """:func:`cross_view_errors` averaged over every pair of ``dataset``."""
    totals = defaultdict(float)
    with torch.no_grad():
        for index in range(len(dataset)):
            sample = dataset[index]
            for name, value in cross_view_errors(model(sample["images"][None]).points, sample).items():
                totals[name] += value / len(dataset)
    return dict(totals)


def no_motion_oracle_error(dataset) -> float:
    """View 2's regr3d in view 1's frame for the true depth predicted as if the camera had not moved (each view's
    true points in its own frame), averaged over every pair: how much of view 2's error the motion alone makes."""
    total = 0.0
    for index in range(len(dataset)):
        sample = dataset[index]
        poses = sample["world_from_cam"][None]
        in_own, _ = ground_truth_points(sample["depth"][None], sample["K"][None], torch.eye(4, dtype=poses.dtype)
                                        .expand_as(poses))
        total += cross_view_errors(in_own, sample)[IN_FIRST_FRAME] / len(dataset)
    return total


def pose_rows(model: torch.nn.Module, dataset, name: str = "dust3r_mini") -> dict:
    """``{"<name>, <method>": pose metrics}`` for both pair-pose methods (whole sequences chained, no clips),
    and ``"no motion"``: only its rotation error (it has no translation direction, and no trajectory to align)."""
    rows = {}
    for method in PAIR_POSE_METHODS:
        result = evaluate(model.eval(), dataset, protocols=["pose"], image_size=(128, 128), pose_method=method,
                          clip_frames=0, progress=False)
        rows[f"{name}, {method}"] = result["protocols"]["pose"]["metrics"]
    rows["no motion"] = {"rpe_rot_deg": no_motion_rotation_error(dataset)}
    return rows


def sequence_spread(model_rows: dict, constant_rows: dict) -> str:
    """One line: each colon sequence's abs_rel over the constant guess's, and on how many the model is lower (a
    domain's figure from two sequences can sit on either side of the constant guess)."""
    in_order = sorted(model_rows, key=lambda name: [int(part) if part.isdigit() else part
                                                   for part in re.split(r"(\d+)", name)])  # S2 before S10
    ratios = {name: model_rows[name]["abs_rel"] / constant_rows[name]["abs_rel"] for name in in_order}
    lower = sum(ratio < 1 for ratio in ratios.values())
    return (f"colon abs_rel over the constant's, per sequence: "
            + ", ".join(f"{name} {ratio:.2f}" for name, ratio in ratios.items())
            + f"; lower on {lower} of {len(ratios)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=Path, required=True, help="held-out synthetic_scenes folder")
    parser.add_argument("--colon", type=Path, required=True, help="synthetic colon folder (SimCol3D layout)")
    parser.add_argument("--pose-scenes", type=Path, default=None,
                        help="held-out synthetic_scenes folder with 3 or more views per scene: adds the pose table")
    parser.add_argument("--pretrained", default="bundled", help="dust3r_mini weights (default: the bundled ones)")
    parser.add_argument("--recipe", type=Path, default=None,
                        help="a training run's recipe.yaml: its backbone (name and config) instead of dust3r_mini, "
                             "with --pretrained its weights")
    parser.add_argument("--out", type=Path, default=Path("runs/domain_gap.json"))
    add_write_docs_argument(parser, "domain_gap")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        torch.set_num_threads(1)
        if args.recipe is None:
            model_name, model = "dust3r_mini", geoadapt.create_backbone("dust3r_mini", pretrained=args.pretrained)
        else:
            # named after the run's folder, e.g. runs/pretrain_wide/recipe.yaml -> pretrain_wide
            model_name = args.recipe.resolve().parent.name
            model = load_model(recipe=args.recipe, pretrained=args.pretrained, device="cpu").model
        models = {model_name: model, "constant depth": ConstantDepth()}
        data = {"generic scenes (held out)": ("synthetic_scenes", args.scenes),
                "synthetic colon": ("simcol3d", args.colon)}
        results, colon_sequences = {}, {}
        print("| data | model | " + " | ".join(METRICS) + " | images |")
        print("|---|---|" + "---|" * (len(METRICS) + 1))
        for data_name, (name, root) in data.items():
            dataset = open_eval_dataset(name, str(root))
            for row_name, row_model in models.items():
                result = evaluate(row_model.eval(), dataset, protocols=["depth"], image_size=(128, 128),
                                  max_depth=dataset_depth_cap(name), progress=False)
                metrics = result["protocols"]["depth"]["metrics"]
                results[f"{data_name} / {row_name}"] = metrics
                if name == "simcol3d":
                    colon_sequences[row_name] = result["protocols"]["depth"]["per_sequence"]
                    results[f"{data_name} / {row_name} per sequence"] = colon_sequences[row_name]
                print(f"| {data_name} | {row_name} | " + " | ".join(f"{metrics[m]:.4f}" for m in METRICS)
                      + f" | {metrics['num_images']} |", flush=True)
            stats = confidence_stats(model, dataset)
            results[f"{data_name} / {model_name} confidence"] = stats
            print(f"confidence on {data_name}: mean log C {stats['mean_log_conf']:.4f}, "
                  f"pixels with C > 1.1: {stats['conf_above_1.1']:.1%}", flush=True)
        print(sequence_spread(colon_sequences[model_name], colon_sequences["constant depth"]), flush=True)
        if args.pose_scenes is not None:
            pose_data = {"generic scenes (held out)": ("synthetic_scenes", args.pose_scenes),
                         "synthetic colon": ("simcol3d", args.colon)}
            print("\n| data | pose | " + " | ".join(POSE_METRICS) + " |")
            print("|---|---|" + "---|" * len(POSE_METRICS))
            for data_name, (name, root) in pose_data.items():
                for row_name, metrics in pose_rows(model, open_eval_dataset(name, str(root)), model_name).items():
                    results[f"{data_name} / pose / {row_name}"] = metrics
                    print(f"| {data_name} | {row_name} | "
                          + " | ".join(f"{metrics[m]:.4f}" if m in metrics else "-" for m in POSE_METRICS) + " |",
                          flush=True)
            pairs = open_eval_dataset("synthetic_scenes", str(args.scenes))
            cross_view = cross_view_table(model, pairs)
            results[f"generic scenes (held out) / {model_name} view-2 regr3d"] = cross_view
            oracle = no_motion_oracle_error(pairs)
            results["generic scenes (held out) / true depth, no motion: view-2 regr3d in view 1's frame"] = oracle
            print("\nview 2's regr3d on the held-out generic pairs: " + ", ".join(f"{name} {value:.4f}"
                                                                             for name, value in cross_view.items())
                  + f"; the true depth with no motion, in view 1's frame: {oracle:.4f}")
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
