"""The paper's ablation on our synthetic colon benchmark: every row adapts the bundled ``dust3r_mini`` on the
training sequences with one variant of ColonAdapter and evaluates the held-out ones (the table of docs/benchmarks.md).

    python benchmarks/colon_synth.py --rows no_adaptation,full --steps 120 --out runs/colon_synth

Data: the demo's fixed sequences (``geoadapt.demo.DEMO_SEQUENCES``: train S1-S3 seeds 1001-1003, test S4-S5 seeds
2001-2002; 24 frames at 128 px), rendered once into ``--cache``. Every row is ``colonadapter_demo`` with the recipe
overrides that ``colon_synth_rows.yaml`` lists for it; nothing is tuned on the test sequences. Each row writes
``OUT/<row>/results.json`` and prints its Markdown table row.

Choosing the number of steps without the test sequences: ``--validation`` also renders the validation sequences
S6, S7 (seeds 3001, 3002; ``VALIDATION_SEQUENCES``) and evaluates them at every step of ``--eval-at``, next to the
test sequences; ``OUT/<row>/curve.json`` holds both, step by step. The schedule is constant and evaluation
leaves the RNG untouched (``Trainer.fit(after_step=...)``), so the model at step k of a long run is the model of a
k-step run::

    python benchmarks/colon_synth.py --rows full --steps 240 --eval-at 60,120,180 --validation
    python benchmarks/colon_synth.py --rows no_adaptation,full --collect --at-step 120   # the table at step 120

Two rows are not the paper's; they separate what the self-supervision misses: ``full_known_intrinsics`` (the full method
warping with the true K instead of the Weiszfeld focal) and ``supervised_ceiling`` (LoRA + DRM trained on the
training sequences' ground truth with the pretraining loss: what these adapters reach when the signal is perfect).
``--train-sequences N`` trains on N sequences (the demo's three, then more with new seeds); ``--set KEY=VALUE``
overrides the recipe of every row.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import torch
import yaml

import geoadapt
from geoadapt.demo import DEMO_SEQUENCES, DEMO_TEST, DEMO_TRAIN, evaluate_model, render_demo_data
from geoadapt.eval.report import summary_rows
from geoadapt.recipe import build_backbone
from geoadapt.train import Trainer

from docs_block import add_write_docs_argument, written_to_docs

# row -> recipe overrides of colonadapter_demo (None: the bundled model, not trained); what each row is: the file.
ROWS_FILE = Path(__file__).with_name("colon_synth_rows.yaml")
ROWS: Dict[str, Optional[List[str]]] = yaml.safe_load(ROWS_FILE.read_text())

# Never trained on or reported as results: only for choosing settings such as the number of steps.
VALIDATION_SEQUENCES: Dict[str, int] = {"S6": 3001, "S7": 3002}
IMAGE_SIZE = (128, 128)

COLUMNS = [("depth", "abs_rel"), ("depth", "sq_rel"), ("depth", "rmse"), ("depth", "a1"),
           ("pose", "clip_chain/ate"), ("pose", "clip_chain/rpe_trans"), ("pose", "clip_chain/rpe_rot_deg"),
           ("pose", "clip_chain/trans_dir_deg"), ("pose", "clip_chain/auc30"),
           ("pointmap", "accuracy"), ("pointmap", "completeness"), ("intrinsics", "focal_abs_rel")]
PROTOCOLS = ("depth", "pose", "pointmap", "intrinsics")


def training_sequences(count: int) -> Dict[str, int]:
    """The first ``count`` training sequences (name -> seed): the demo's S1-S3, then S8, S9, ... (seed 1000 + n).

    S4-S7 are taken by the test and validation sequences, so the numbering skips them.
    """
    if count < 1:
        raise ValueError(f"the number of training sequences must be at least 1, got {count}")
    numbers = [1, 2, 3] + list(range(8, 8 + max(count - 3, 0)))
    return {f"S{number}": 1000 + number for number in numbers[:count]}


def demo_recipe(root: Path, overrides: Sequence[str] = ()):
    """``colonadapter_demo`` on the sequences rendered in ``root``, with ``overrides`` (``key.sub=value``)."""
    return geoadapt.load_recipe("colonadapter_demo", list(overrides), environ={"GEOADAPT_DEMO_COLON_ROOT": str(root)})


def build_recipe(row: str, root: Path, steps: int, device: str, seed: int, train: Sequence[str] = DEMO_TRAIN,
                 overrides: Sequence[str] = ()):
    """``colonadapter_demo`` with ``row``'s overrides, then ``overrides`` (``key.sub=value``, applied to every row)."""
    row_overrides = ROWS[row]
    if row_overrides is None:
        raise ValueError(f"row {row!r} trains nothing, so it has no recipe")
    return demo_recipe(root, [*row_overrides, f"data.split=[{', '.join(train)}]", f"train.steps={steps}",
                              f"train.device={device}", f"train.seed={seed}", *overrides])


def zero_shot_backbone(root: Path, overrides: Sequence[str] = ()) -> torch.nn.Module:
    """The backbone ``colonadapter_demo`` (with ``overrides``) starts from, without adapters: what every trained row
    adapts, so ``--set backbone.pretrained=FILE`` moves the zero-shot row with them."""
    return build_backbone(demo_recipe(root, overrides).backbone)


def run_row(row: str, root: Path, out: Path, steps: int, device: str, seed: int, progress: bool,
            eval_at: Sequence[int] = (), validation_root: Optional[Path] = None,
            sequences: Optional[Dict[str, int]] = None, overrides: Sequence[str] = ()) -> Dict[str, Any]:
    """Adapt with ``row``'s variant for ``steps`` main steps and evaluate the test sequences (and, at each step of
    ``eval_at``, the test and the validation sequences into ``OUT/<row>/curve.json``).

    ``sequences`` (name -> seed) are those rendered in ``root``: the test sequences and the training ones (default:
    the demo's); every one of them that is not a test sequence is trained on. ``overrides``: see ``build_recipe``.
    """
    sequences = dict(DEMO_SEQUENCES if sequences is None else sequences)
    train = [name for name in sequences if name not in DEMO_TEST]
    started = time.time()
    trains = ROWS[row] is not None
    curve: List[Dict[str, Any]] = []

    def record(model: torch.nn.Module, step: int) -> None:
        point: Dict[str, Any] = {"step": step,
                                 "test": evaluate_model(model, root, DEMO_TEST, IMAGE_SIZE, protocols=PROTOCOLS,
                                                        progress=False)}
        if validation_root is not None:
            point["validation"] = evaluate_model(model, validation_root, list(VALIDATION_SEQUENCES), IMAGE_SIZE,
                                                 protocols=PROTOCOLS, progress=False)
        curve.append(point)
        print(curve_line(row, point), flush=True)

    if trains:
        recipe = build_recipe(row, root, steps, device, seed, train, overrides)
        trainer = Trainer(recipe, out / row / "run", progress=progress)

        def after_step(trainer: Trainer) -> None:
            main_step = trainer.step - trainer.warmup_stage_steps
            if main_step in eval_at and main_step != steps:
                record(trainer.model, main_step)

        trainer.fit(after_step=after_step)
        model = trainer.model
    else:
        model = zero_shot_backbone(root, overrides).to(device)
    if eval_at or validation_root is not None:
        record(model, steps if trains else 0)
        results = curve[-1]["test"]
    else:
        results = evaluate_model(model, root, DEMO_TEST, IMAGE_SIZE, protocols=PROTOCOLS, progress=progress)
    results["settings"].update(row=row, steps=steps if trains else 0, seed=seed, overrides=list(overrides),
                               seconds=round(time.time() - started, 1), train=train,
                               test=list(DEMO_TEST), sequences=sequences)
    (out / row).mkdir(parents=True, exist_ok=True)
    (out / row / "results.json").write_text(json.dumps(results, indent=2, default=str))
    if curve:
        (out / row / "curve.json").write_text(json.dumps(curve, indent=2, default=str))
    return results


def curve_line(row: str, point: Dict[str, Any]) -> str:
    """``row step k: validation abs_rel ..., test abs_rel ...`` for the log."""
    parts = [f"{row} step {point['step']}:"]
    for split in ("validation", "test"):
        if split in point:
            values = {(protocol, metric): value for protocol, metric, value in summary_rows(point[split])}
            parts.append(f"{split} abs_rel {values[('depth', 'abs_rel')]:.4f} "
                         f"ate {values[('pose', 'clip_chain/ate')]:.4f}")
    return " ".join(parts)


def table_row(row: str, results: Dict[str, Any]) -> str:
    values = {(protocol, metric): value for protocol, metric, value in summary_rows(results)}
    cells = [f"{values[key]:.4f}" if isinstance(values.get(key), float) else "n/a" for key in COLUMNS]
    return f"| {row} | " + " | ".join(cells) + " |"


def table_header() -> List[str]:
    names = [f"{protocol} {metric}" for protocol, metric in COLUMNS]
    return ["| row | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]


def collect(out: Path, rows: Sequence[str], step: Optional[int]) -> List[str]:
    """The results table of finished ``rows`` under ``out`` (at main step ``step`` of their curves when given), then
    each row's curve: validation and test abs_rel and ATE at every evaluated step."""
    lines = table_header()
    curves: Dict[str, List[Dict[str, Any]]] = {}
    for row in rows:
        path = out / row / "curve.json"
        curve = json.loads(path.read_text()) if path.is_file() else []
        curves[row] = curve
        points = {point["step"]: point["test"] for point in curve}
        if step is not None and ROWS[row] is not None:
            if step not in points:
                raise SystemExit(f"{path} has no evaluation at step {step} (it has {sorted(points)})")
            results = points[step]
        else:
            results = json.loads((out / row / "results.json").read_text())
        lines.append(table_row(row, results))
    lines += ["", "| row | step | validation abs_rel | test abs_rel | validation ATE | test ATE |",
              "|---|---|---|---|---|---|"]
    for row, curve in curves.items():
        for point in curve:
            cells = []
            for key in (("depth", "abs_rel"), ("pose", "clip_chain/ate")):
                for split in ("validation", "test"):
                    values = {(p, m): v for p, m, v in summary_rows(point[split])} if split in point else {}
                    cells.append(f"{values[key]:.4f}" if key in values else "n/a")
            lines.append(f"| {row} | {point['step']} | {cells[0]} | {cells[1]} | {cells[2]} | {cells[3]} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", default="no_adaptation,full", help=f"comma-separated rows of {sorted(ROWS)}")
    parser.add_argument("--steps", type=int, default=120, help="adaptation steps per row (default 120, the demo's)")
    parser.add_argument("--out", type=Path, default=Path("runs/colon_synth"))
    parser.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "geoadapt" / "demo_colon")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0, help="training seed of every row")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 is polite on a shared machine)")
    parser.add_argument("--eval-at", default="", help="comma-separated main steps at which to evaluate too "
                                                      "(curve.json; the last is always --steps)")
    parser.add_argument("--validation", action="store_true",
                        help="also evaluate the validation sequences S6, S7 (for choosing --steps)")
    parser.add_argument("--train-sequences", type=int, default=len(DEMO_TRAIN),
                        help="number of training sequences (default 3, the demo's S1-S3; more: S8, S9, ... with "
                             "seeds 1008, 1009, ..., rendered into CACHE_trainN)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a recipe override for every row, e.g. objective.pose_net_options.output_scale=0.01 "
                             "(repeatable; choose such settings on the validation sequences only)")
    parser.add_argument("--collect", action="store_true",
                        help="train nothing: print the table of the --rows already under --out, and their curves")
    parser.add_argument("--at-step", type=int, default=None,
                        help="with --collect: take each trained row's evaluation at this main step of its curve")
    parser.add_argument("--no-progress", action="store_true")
    add_write_docs_argument(parser, "colon_synth")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        eval_at = sorted({int(step) for step in args.eval_at.split(",") if step})
        if any(not 0 < step <= args.steps for step in eval_at):
            raise SystemExit(f"--eval-at {args.eval_at}: every step must be in 1..--steps ({args.steps})")
        rows = [row for row in args.rows.split(",") if row]
        unknown = sorted(set(rows) - set(ROWS))
        if unknown:
            raise SystemExit(f"unknown rows {unknown}; choose from {sorted(ROWS)}")
        if args.collect:
            print("\n".join(collect(args.out, rows, args.at_step)))
            return
        torch.set_num_threads(args.threads)
        sequences = dict(DEMO_SEQUENCES)
        cache = args.cache
        if args.train_sequences != len(DEMO_TRAIN):
            sequences = {**training_sequences(args.train_sequences),
                         **{name: DEMO_SEQUENCES[name] for name in DEMO_TEST}}
            cache = cache.with_name(f"{cache.name}_train{args.train_sequences}")
        root = render_demo_data(cache, sequences, 24, IMAGE_SIZE[0], progress=not args.no_progress)
        validation_root = (render_demo_data(args.cache.with_name(args.cache.name + "_validation"), VALIDATION_SEQUENCES,
                                            24, IMAGE_SIZE[0], progress=not args.no_progress)
                           if args.validation else None)
        lines = table_header()
        print("\n".join(lines), flush=True)
        for row in rows:
            line = table_row(row, run_row(row, root, args.out, args.steps, args.device, args.seed, not args.no_progress,
                                             eval_at, validation_root, sequences, args.set))
            print(line, flush=True)
            lines.append(line)
        (args.out / "table.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
