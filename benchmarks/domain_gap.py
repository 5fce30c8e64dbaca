"""The domain gap of the bundled ``dust3r_mini``: depth protocol on held-out generic scenes vs synthetic colon,
each beside a constant-depth baseline (what a model that knows nothing scores after median scaling), and the
model's confidence on each (a confidence stuck at its floor C = 1 makes the confidence-weighted losses inert).

    geoadapt data synth-scenes runs/pretrain_data/scenes_heldout --scenes 40 --views 2 --size 128 --seed 100000
    geoadapt data synth-colon runs/colon_test --sequences 2 --frames 24 --size 128 --seed 2001
    python benchmarks/domain_gap.py --scenes runs/pretrain_data/scenes_heldout --colon runs/colon_test

The training scenes used seeds 0-4999, so seeds from 100000 are held out; the colon sequences are the demo's test
sequences S4, S5 (seeds 2001, 2002).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

import geoadapt
from geoadapt.backbone import GeometryBackbone
from geoadapt.eval.evaluate import dataset_depth_cap, evaluate, open_eval_dataset
from geoadapt.output import GeometryOutput

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1")


class ConstantDepth(GeometryBackbone):
    """Every pixel at depth 1 (z only; the depth protocol's median scaling then gives the median ground truth)."""

    def __init__(self) -> None:
        super().__init__()
        self.anchor = torch.nn.Parameter(torch.zeros(()), requires_grad=False)  # gives the model a device

    @property
    def patch_size(self) -> int:
        return 1

    def forward(self, images: torch.Tensor) -> GeometryOutput:
        batch, views, _, height, width = images.shape
        points = torch.zeros(batch, views, height, width, 3, device=images.device)
        points[..., 2] = 1.0
        return GeometryOutput(points=points, conf=torch.ones(batch, views, height, width, device=images.device))


def confidence_stats(model: torch.nn.Module, dataset) -> dict:
    """Mean log C and the fraction of pixels with C > 1.1 of the first view's confidence, over every sample."""
    log_confidence, above = [], []
    with torch.no_grad():
        for index in range(len(dataset)):
            confidence = model(dataset[index]["images"][None]).conf[:, 0]
            log_confidence.append(confidence.log().mean().item())
            above.append((confidence > 1.1).double().mean().item())
    return {"mean_log_conf": sum(log_confidence) / len(log_confidence), "conf_above_1.1": sum(above) / len(above)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=Path, required=True, help="held-out synthetic_scenes folder")
    parser.add_argument("--colon", type=Path, required=True, help="synthetic colon folder (SimCol3D layout)")
    parser.add_argument("--pretrained", default="bundled", help="dust3r_mini weights (default: the bundled ones)")
    parser.add_argument("--out", type=Path, default=Path("runs/domain_gap.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    models = {"dust3r_mini": geoadapt.create_backbone("dust3r_mini", pretrained=args.pretrained),
              "constant depth": ConstantDepth()}
    data = {"generic scenes (held out)": ("synthetic_scenes", args.scenes), "synthetic colon": ("simcol3d", args.colon)}
    results = {}
    print("| data | model | " + " | ".join(METRICS) + " | images |")
    print("|---|---|" + "---|" * (len(METRICS) + 1))
    for data_name, (name, root) in data.items():
        dataset = open_eval_dataset(name, str(root))
        for model_name, model in models.items():
            result = evaluate(model.eval(), dataset, protocols=["depth"], image_size=(128, 128),
                              max_depth=dataset_depth_cap(name), progress=False)
            metrics = result["protocols"]["depth"]["metrics"]
            results[f"{data_name} / {model_name}"] = metrics
            print(f"| {data_name} | {model_name} | " + " | ".join(f"{metrics[m]:.4f}" for m in METRICS)
                  + f" | {metrics['num_images']} |", flush=True)
        stats = confidence_stats(models["dust3r_mini"], dataset)
        results[f"{data_name} / dust3r_mini confidence"] = stats
        print(f"confidence on {data_name}: mean log C {stats['mean_log_conf']:.4f}, "
              f"pixels with C > 1.1: {stats['conf_above_1.1']:.1%}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
