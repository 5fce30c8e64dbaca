"""The real user's path at full size on the CPU: official ViT-L 512_dpt checkpoint -> train -> eval --run -> export.

The checkpoint is an official-format ``.pth`` (``args.model`` + ``model``, the official keys of
``DUSt3R_ViTLarge_BaseDecoder_512_dpt``) with procedural weights (``geoadapt.backbones.dust3r.procedural``: the
same bits on every machine, nothing downloaded); the data a few frames of a rendered colon in the SimCol3D layout.
``geoadapt train colonadapter`` runs ``--steps`` steps (no warm-up stage) at batch 1 and 224 x 224, then
``geoadapt eval --run`` (depth protocol) and ``geoadapt export --format dust3r-pth`` (the DRM is attached, so the
geoadapt format is written, with a warning). Reports the wall time of each stage and the process's peak resident
memory (everything: Python, torch, the 2.3 GB of weights)::

    python benchmarks/full_size_run.py --work /tmp/full_size [--steps 2] [--frames 4]
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path
from typing import Dict

import torch

from docs_block import add_write_docs_argument, written_to_docs

REFERENCE = Path(__file__).resolve().parents[1] / "tests" / "reference" / "dust3r"
KEYS_FILE = REFERENCE / "keys_DUSt3R_ViTLarge_BaseDecoder_512_dpt.json"
SALT = "full_size_run"


def write_official_checkpoint(path: Path) -> Path:
    """An official-format DUSt3R 512_dpt ``.pth`` with procedural weights (the aliased DPT keys included)."""
    from geoadapt.backbones.dust3r import procedural_state_dict

    keys = json.loads(KEYS_FILE.read_text())
    entries = keys["state_dict"]
    state = procedural_state_dict({e["key"]: e["shape"] for e in entries}, SALT,
                                  {e["key"]: e["alias_of"] for e in entries if e.get("alias_of")})
    torch.save({"args": argparse.Namespace(model=keys["model_string_in_checkpoint_args"]), "model": state}, path)
    return path


def write_colon_frames(root: Path, frames: int, size: int) -> Path:
    """Sequence S1 of SyntheticColon I (in ``train_colon1``), ``frames`` rendered frames at ``size`` x ``size``."""
    from geoadapt.data import write_simcol_sequence
    from geoadapt.data.synthetic import render_colon_sequence

    sequence = render_colon_sequence(1, frames, size, size)
    write_simcol_sequence(root / "SyntheticColon_I", "S1", sequence.images, sequence.depth, sequence.world_from_cam,
                          sequence.K[0])
    return root


def run_path(work: Path, steps: int = 2, frames: int = 4) -> Dict[str, float]:
    """Train, evaluate and export at full size under ``work``; returns the seconds of each stage."""
    from geoadapt.cli.main import main

    work.mkdir(parents=True, exist_ok=True)
    timings: Dict[str, float] = {}
    started = time.perf_counter()
    checkpoint = write_official_checkpoint(work / "DUSt3R_ViTLarge_BaseDecoder_512_dpt.pth")
    data = write_colon_frames(work / "SimCol3D", frames, 224)
    timings["inputs_s"] = time.perf_counter() - started
    stages = {
        "train_s": ["train", "colonadapter", "--out", str(work / "run"), "--no-progress",
                    f"backbone.pretrained={checkpoint}", f"data.root={data}", "train.epochs=null",
                    f"train.steps={steps}", "train.warmup_stage=null", "train.batch_size=1", "train.device=cpu",
                    "train.checkpoint_every=1000"],
        "eval_s": ["eval", "--run", str(work / "run"), "--data", f"simcol3d:{data}", "--split", "S1",
                   "--protocol", "depth", "--device", "cpu", "--batch-size", "1", "--out", str(work / "eval"),
                   "--no-progress"],
        "export_s": ["export", str(work / "run"), "--format", "dust3r-pth", "--out", str(work / "adapted.pth")],
    }
    for name, argv in stages.items():
        started = time.perf_counter()
        if main(argv) != 0:
            raise RuntimeError(f"geoadapt {' '.join(argv)} failed")
        timings[name] = time.perf_counter() - started
    timings["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    return timings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="folder for the checkpoint, data, run and export")
    parser.add_argument("--steps", type=int, default=2, help="training steps")
    parser.add_argument("--frames", type=int, default=4, help="rendered frames of the sequence")
    add_write_docs_argument(parser, "full_size_run")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        print(json.dumps(run_path(args.work, args.steps, args.frames), indent=2))


if __name__ == "__main__":
    main()
