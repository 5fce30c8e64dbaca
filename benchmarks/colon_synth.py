"""The paper's ablation on our synthetic colon benchmark: every row adapts the bundled ``dust3r_mini`` on the
training sequences with one variant of ColonAdapter and evaluates the held-out ones (docs/results.md).

    python benchmarks/colon_synth.py --rows no_adaptation,full --steps 60 --out runs/colon_synth

Data: the demo's fixed sequences (``geoadapt.demo.DEMO_SEQUENCES``: train S1-S3 seeds 1001-1003, test S4-S5 seeds
2001-2002; 24 frames at 128 px), rendered once into ``--cache``. Every row starts from the recipe
``colonadapter_demo`` and changes only what the row names; nothing is tuned on the test sequences. Each row writes
``OUT/<row>/results.json`` and prints its Markdown table row.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Dict, List

import torch

import geoadapt
from geoadapt.demo import DEMO_SEQUENCES, DEMO_TEST, DEMO_TRAIN, evaluate_model, render_demo_data
from geoadapt.eval.report import summary_rows
from geoadapt.train import Trainer

GEOMETRY_OFF = {"lambda_flow": 0.0, "lambda_pose": 0.0}
# The official code's plain centre-frame photometric term takes the confidence-weighted term's place.
CONFIDENCE_OFF = {"lambda_conf": 0.0, "lambda_photo_centre": 1.0}

# row -> (train?, keep the DRM?, objective option changes, DRM option changes)
ROWS: Dict[str, Dict[str, Any]] = {
    "no_adaptation": {"train": False},
    "photo_only": {"drm": False, "objective": GEOMETRY_OFF},           # confidence-weighted photometric, LoRA
    "photo_geometry": {"drm": False, "objective": {}},                 # + geometry consistency = LoRA-only baseline
    "drm_no_geometry": {"drm": True, "objective": GEOMETRY_OFF},
    "drm_geometry_no_confidence": {"drm": True, "objective": CONFIDENCE_OFF},
    "full": {"drm": True, "objective": {}},                            # zero_conv fusion
    "fusion_cbam": {"drm": True, "objective": {}, "fusion": "cbam"},
    "fusion_feature_exchange": {"drm": True, "objective": {}, "fusion": "feature_exchange"},
}

COLUMNS = [("depth", "abs_rel"), ("depth", "sq_rel"), ("depth", "rmse"), ("depth", "a1"),
           ("pose", "clip_chain/ate"), ("pose", "clip_chain/rpe_trans"), ("pose", "clip_chain/rpe_rot_deg"),
           ("pointmap", "accuracy"), ("pointmap", "completeness"), ("intrinsics", "focal_abs_rel")]
PROTOCOLS = ("depth", "pose", "pointmap", "intrinsics")


def build_recipe(row: str, root: Path, steps: int, device: str, seed: int):
    spec = ROWS[row]
    recipe = geoadapt.load_recipe("colonadapter_demo", [f"train.steps={steps}", f"train.device={device}",
                                                        f"train.seed={seed}"],
                                  environ={"GEOADAPT_DEMO_COLON_ROOT": str(root)})
    recipe.data.split = list(DEMO_TRAIN)
    if not spec.get("drm", True):
        recipe.adapters = [adapter for adapter in recipe.adapters if adapter.name != "drm"]
    for adapter in recipe.adapters:
        if adapter.name == "drm" and "fusion" in spec:
            adapter.options["fusion"] = spec["fusion"]
    recipe.objective.options.update(spec.get("objective", {}))
    return recipe


def run_row(row: str, root: Path, out: Path, steps: int, device: str, seed: int, progress: bool) -> Dict[str, Any]:
    started = time.time()
    image_size = (128, 128)
    if ROWS[row].get("train", True):
        recipe = build_recipe(row, root, steps, device, seed)
        trainer = Trainer(recipe, out / row / "run", progress=progress)
        trainer.fit()
        model = trainer.model
    else:
        model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").to(device)
    results = evaluate_model(model, root, DEMO_TEST, image_size, protocols=PROTOCOLS, progress=progress)
    results["settings"].update(row=row, steps=steps if ROWS[row].get("train", True) else 0, seed=seed,
                               seconds=round(time.time() - started, 1), train=list(DEMO_TRAIN),
                               test=list(DEMO_TEST), sequences=DEMO_SEQUENCES)
    (out / row).mkdir(parents=True, exist_ok=True)
    (out / row / "results.json").write_text(json.dumps(results, indent=2, default=str))
    return results


def table_row(row: str, results: Dict[str, Any]) -> str:
    values = {(protocol, metric): value for protocol, metric, value in summary_rows(results)}
    cells = [f"{values[key]:.4f}" if isinstance(values.get(key), float) else "n/a" for key in COLUMNS]
    return f"| {row} | " + " | ".join(cells) + " |"


def table_header() -> List[str]:
    names = [f"{protocol} {metric}" for protocol, metric in COLUMNS]
    return ["| row | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", default="no_adaptation,full", help=f"comma-separated rows of {sorted(ROWS)}")
    parser.add_argument("--steps", type=int, default=60, help="adaptation steps per row (default 60, the demo's)")
    parser.add_argument("--out", type=Path, default=Path("runs/colon_synth"))
    parser.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "geoadapt" / "demo_colon")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0, help="training seed of every row")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 is polite on a shared machine)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()
    rows = [row for row in args.rows.split(",") if row]
    unknown = sorted(set(rows) - set(ROWS))
    if unknown:
        raise SystemExit(f"unknown rows {unknown}; choose from {sorted(ROWS)}")
    torch.set_num_threads(args.threads)
    root = render_demo_data(args.cache, DEMO_SEQUENCES, 24, 128, progress=not args.no_progress)
    lines = table_header()
    print("\n".join(lines), flush=True)
    for row in rows:
        line = table_row(row, run_row(row, root, args.out, args.steps, args.device, args.seed, not args.no_progress))
        print(line, flush=True)
        lines.append(line)
    (args.out / "table.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
