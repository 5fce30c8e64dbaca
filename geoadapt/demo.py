"""``geoadapt demo``: the whole method on a laptop CPU, from nothing to a before / after report.

1. render a small synthetic colonoscopy set (SimCol3D layout; cached: a second run reuses it),
2. load the bundled pretrained ``dust3r_mini`` and evaluate it zero-shot on the held-out sequences (depth and pose
   protocols),
3. adapt it with the recipe ``colonadapter_demo`` (LoRA + DRM + the full ColonAdapter objective) on the training
   sequences, with the poses refined by photometric alignment (the backbone's pair from its own point-map pose)
   and the focal fitted from the video (:data:`POSE_ALIGNMENT`, chosen on the validation sequences;
   ``pose_alignment=False`` for the paper's objective alone),
4. evaluate the adapted model on the held-out sequences again,
5. write a report folder: ``report.md`` (before / after table), ``depth_*.png`` (input, ground truth, before,
   after), ``trajectory.png``, ``loss.png``, ``results_before.json`` / ``results_after.json`` and the training run.

The sequences and their seeds are fixed (:data:`DEMO_SEQUENCES`); training never sees the test sequences.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import torch

__all__ = ["DEMO_SEQUENCES", "DEMO_TRAIN", "DEMO_TEST", "DemoSettings", "render_demo_data", "evaluate_model", "run_demo",
           "comparison_rows", "format_comparison"]

logger = logging.getLogger("geoadapt.demo")

DEMO_SEQUENCES: Dict[str, int] = {"S1": 1001, "S2": 1002, "S3": 1003, "S4": 2001, "S5": 2002}
"""Sequence name -> render seed of the demo set (also the benchmark's default split)."""
DEMO_TRAIN: Tuple[str, ...] = ("S1", "S2", "S3")
DEMO_TEST: Tuple[str, ...] = ("S4", "S5")

# The headline rows of the before / after table: (protocol, metric, lower is better).
HEADLINE = (("depth", "abs_rel", True), ("depth", "sq_rel", True), ("depth", "rmse", True),
            ("depth", "rmse_log", True), ("depth", "a1", False), ("pose", "clip_chain/ate", True),
            ("pose", "clip_chain/rpe_trans", True), ("pose", "clip_chain/rpe_rot_deg", True),
            ("pose", "clip_chain/trans_dir_deg", True), ("pose", "clip_chain/auc30", False))


POSE_ALIGNMENT = ("objective.pose_alignment_steps=[30,15]", "objective.pose_alignment_focal=true",
                  "objective.lambda_focal_alignment=0.1", "objective.pose_alignment_start=point_maps")
"""The demo's options beyond the paper's objective, each adopted by a rule fixed before scoring on the validation
sequences: the alignment and the fitted focal lower the abs_rel, starting the backbone's pair from its point-map
pose lowers the RPE rotation (docs/benchmarks.md, the ablation section)."""


@dataclass
class DemoSettings:
    """What the demo renders, trains and evaluates (defaults fit in minutes on a 2-core CPU)."""

    out: Path = Path("geoadapt_demo")
    cache: Path = field(default_factory=lambda: Path.home() / ".cache" / "geoadapt" / "demo_colon")
    frames: int = 24
    size: int = 128
    steps: Optional[int] = None          # None: the recipe's train.steps
    device: Optional[str] = None         # None: CUDA when available
    recipe: str = "colonadapter_demo"
    pose_alignment: bool = True          # POSE_ALIGNMENT before ``overrides``
    overrides: Sequence[str] = ()
    sequences: Dict[str, int] = field(default_factory=lambda: dict(DEMO_SEQUENCES))
    train: Sequence[str] = DEMO_TRAIN
    test: Sequence[str] = DEMO_TEST
    clip_frames: int = 10
    depth_frames: int = 3
    progress: bool = True

    def __post_init__(self) -> None:
        from .checks import check_in_range

        check_in_range(self.frames, "frames", 4)
        check_in_range(self.size, "size", 32)
        if self.steps is not None:
            check_in_range(self.steps, "steps", 1)
        unknown = sorted((set(self.train) | set(self.test)) - set(self.sequences))
        if unknown:
            raise ValueError(f"train / test name sequences {unknown} that are not in sequences "
                             f"({sorted(self.sequences)})")
        if set(self.train) & set(self.test):
            raise ValueError(f"train and test sequences overlap: {sorted(set(self.train) & set(self.test))}")


def render_demo_data(root: Path, sequences: Dict[str, int], frames: int, size: int, *,
                     progress: bool = True) -> Path:
    """Render ``sequences`` (name -> seed) at ``size`` px into ``root`` in the SimCol3D layout, unless done already.

    ``root/demo_data.json`` records what was rendered; it is removed first and written last, so an interrupted
    render is redone, and each sequence's frames are replaced whole (none of an earlier render's are left).
    A lock file beside ``root`` makes processes that share the cache wait for one render instead of writing the
    same files while another reads them.
    """
    from filelock import FileLock

    root = Path(root)
    root.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(root.parent / f".{root.name}.lock")):
        return _render_unless_cached(root, sequences, frames, size, progress)


def _render_unless_cached(root: Path, sequences: Dict[str, int], frames: int, size: int, progress: bool) -> Path:
    from tqdm.auto import tqdm

    from .data import write_simcol_sequence
    from .data.synthetic import render_colon_sequence

    manifest = root / "demo_data.json"
    wanted = {"format": "geoadapt-demo-colon-1", "frames": frames, "size": size, "sequences": sequences}
    if manifest.is_file() and json.loads(manifest.read_text()) == wanted:
        logger.info("using the cached demo data in %s", root)
        return root
    manifest.unlink(missing_ok=True)  # a render stopped half-way must not pass for the earlier one
    root.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(sequences) * frames, desc="render colon", unit="frame", disable=not progress)
    for name, seed in sequences.items():
        sequence = render_colon_sequence(seed, frames, size, size, name=name)
        folder = root / f"SyntheticColon_{name}"
        write_simcol_sequence(folder, name, sequence.images, sequence.depth, sequence.world_from_cam, sequence.K[0])
        (folder / f"params_{name}.json").write_text(json.dumps(sequence.params, indent=1) + "\n")
        bar.update(frames)
    bar.close()
    manifest.write_text(json.dumps(wanted, indent=1) + "\n")
    return root


def evaluate_model(model: torch.nn.Module, root: Path, split: Sequence[str], image_size: Tuple[int, int], *,
                   clip_frames: int = 10, protocols: Sequence[str] = ("depth", "pose"),
                   progress: bool = True) -> Dict[str, Any]:
    """The ``protocols`` (pose clips: chained pair poses) on ``split`` of the SimCol3D-layout ``root``."""
    from .eval.evaluate import dataset_depth_cap, evaluate, open_eval_dataset

    dataset = open_eval_dataset("simcol3d", str(root), split=list(split))
    was_training = model.training
    model.eval()
    try:
        return evaluate(model, dataset, protocols=list(protocols), image_size=image_size,
                        max_depth=dataset_depth_cap("simcol3d"), clip_frames=clip_frames, clip_methods=["chain"],
                        progress=progress)
    finally:
        model.train(was_training)


def _lookup(results: Dict[str, Any], protocol: str, metric: str) -> Optional[float]:
    from .eval.report import summary_rows

    for row_protocol, row_metric, value in summary_rows(results):
        if row_protocol == protocol and row_metric == metric:
            return float(value) if isinstance(value, (int, float)) else None
    return None


def comparison_rows(before: Dict[str, Any], after: Dict[str, Any]) -> List[Tuple[str, Optional[float],
                                                                               Optional[float], str]]:
    """``(metric, zero-shot, adapted, verdict)`` for the headline metrics present in both results."""
    rows = []
    for protocol, metric, lower_better in HEADLINE:
        old, new = _lookup(before, protocol, metric), _lookup(after, protocol, metric)
        if old is None and new is None:
            continue
        verdict = ""
        if old is not None and new is not None and math.isfinite(old) and math.isfinite(new) and old != new:
            verdict = "better" if (new < old) == lower_better else "worse"
        rows.append((f"{protocol} {metric}", old, new, verdict))
    return rows


def format_comparison(rows: Sequence[Tuple[str, Optional[float], Optional[float], str]]) -> str:
    """A Markdown table of :func:`comparison_rows`."""
    def cell(value: Optional[float]) -> str:
        return "n/a" if value is None else f"{value:.4f}"

    lines = ["| metric | zero-shot | adapted | |", "|---|---|---|---|"]
    lines += [f"| {name} | {cell(old)} | {cell(new)} | {verdict} |" for name, old, new, verdict in rows]
    return "\n".join(lines)


@torch.no_grad()
def _depth_maps(model: torch.nn.Module, pairs: torch.Tensor) -> torch.Tensor:
    """Predicted z-depth of each pair's first view: ``pairs [N, 2, 3, H, W]`` -> ``[N, H, W]``."""
    was_training = model.training
    model.eval()
    depth = model(pairs).points[:, 0, ..., 2].float().cpu()
    model.train(was_training)
    return depth


def _median_scaled(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    valid = gt > 0
    if not valid.any():
        return pred
    return pred * (gt[valid].median() / pred[valid].median().clamp_min(1e-8))


def _save_depth_figures(out: Path, frames: List[Tuple[str, int, torch.Tensor, torch.Tensor]],
                        before: torch.Tensor, after: torch.Tensor) -> List[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for k, (sequence, frame, image, gt) in enumerate(frames):
        valid = gt > 0
        maps = [gt, _median_scaled(before[k], gt), _median_scaled(after[k], gt)]
        low, high = (float(gt[valid].min()), float(gt[valid].max())) if valid.any() else (None, None)
        figure, axes = plt.subplots(1, 4, figsize=(12, 3.3))
        axes[0].imshow(image.permute(1, 2, 0).clamp(0, 1).numpy())
        titles = ("ground truth depth", "zero-shot (median-scaled)", "adapted (median-scaled)")
        for axis, depth, title in zip(axes[1:], maps, titles):
            shown = axis.imshow(depth.numpy(), cmap="magma_r", vmin=low, vmax=high)
            axis.set_title(title, fontsize=9)
        axes[0].set_title(f"input {sequence} frame {frame}", fontsize=9)
        for axis in axes:
            axis.axis("off")
        figure.colorbar(shown, ax=list(axes), fraction=0.015, label="depth (mm)")
        path = out / f"depth_{sequence}_{frame:04d}.png"
        figure.savefig(path, dpi=90, bbox_inches="tight")
        plt.close(figure)
        paths.append(path)
    return paths


def _chain(model: torch.nn.Module, images: torch.Tensor) -> torch.Tensor:
    from .predict import chain_trajectory  # the pose protocol's own chaining, reused as is

    was_training = model.training
    model.eval()
    with torch.no_grad():
        trajectory = chain_trajectory(model, images, 4, "procrustes")
    model.train(was_training)
    return trajectory


def _save_trajectory(path: Path, name: str, gt: torch.Tensor, before: torch.Tensor, after: torch.Tensor) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .eval.metrics import align_trajectory

    figure, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    curves = [("ground truth", gt.double(), "k-"), ("zero-shot", align_trajectory(before, gt), "C3.--"),
              ("adapted", align_trajectory(after, gt), "C2.-")]
    for label, trajectory, style in curves:
        centres = trajectory[:, :3, 3].numpy()
        axes[0].plot(centres[:, 0], centres[:, 2], style, label=label, markersize=3)
        axes[1].plot(centres[:, 0], centres[:, 1], style, label=label, markersize=3)
    axes[0].set_xlabel("x (mm)"), axes[0].set_ylabel("z (mm)"), axes[0].set_title("top view (x-z)")
    axes[1].set_xlabel("x (mm)"), axes[1].set_ylabel("y (mm)"), axes[1].set_title("front view (x-y)")
    for axis in axes:
        axis.axis("equal")
        axis.legend(fontsize=8)
    figure.suptitle(f"{name}: chained pair poses, Sim(3)-aligned to the ground truth", fontsize=10)
    figure.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(figure)
    return path


def _save_loss_curve(path: Path, history: List[Dict[str, float]]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3.5))
    for key, label in (("main/loss", "main (adapters, appearance and pose nets)"), ("flow/loss", "flow net")):
        points = [(entry.get("step", index + 1), entry[key]) for index, entry in enumerate(history) if key in entry]
        if points:
            steps, values = zip(*points)
            axis.plot(steps, values, label=label)
    axis.set_xlabel("step"), axis.set_ylabel("loss"), axis.set_title("adaptation losses")
    axis.legend(fontsize=8)
    figure.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(figure)
    return path


def _test_frames(root: Path, split: Sequence[str], count: int):
    """``count`` pairs spread over the test sequences: ``([(sequence, frame, image, gt depth)], pairs [n, 2, 3, H, W])``.

    The demo renders at the model's input size, so frames go in as they are (no framing).
    """
    from .eval.evaluate import open_eval_dataset

    dataset = open_eval_dataset("simcol3d", str(root), split=list(split))
    picks = [round(i * (len(dataset) - 1) / max(count - 1, 1)) for i in range(count)]
    samples = [dataset[index] for index in picks]
    frames = [(s["sequence"], int(s["frame_index"][0]), s["images"][0], s["depth"][0]) for s in samples]
    return frames, torch.stack([s["images"][:2] for s in samples])


def _sequence_frames(root: Path, name: str, count: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """The first ``count`` frames of sequence ``name``: ``(images [n, 3, H, W], world_from_cam [n, 4, 4])``."""
    from .registry import DATASETS

    dataset = DATASETS.get("simcol3d").open(str(root), split=[name], offsets=(0,))
    samples = [dataset[i] for i in range(min(count, len(dataset)))]
    return torch.stack([s["images"][0] for s in samples]), torch.stack([s["world_from_cam"][0] for s in samples])


def _demo_recipe(settings: DemoSettings, root: Path, device: str):
    """The demo's recipe with its steps, device, rendered data, training sequences and size filled in."""
    import geoadapt

    overrides = [*(POSE_ALIGNMENT if settings.pose_alignment else ()), *settings.overrides]
    if settings.steps is not None:
        overrides.append(f"train.steps={settings.steps}")
    overrides.append(f"train.device={device}")
    recipe = geoadapt.load_recipe(settings.recipe, overrides, environ={"GEOADAPT_DEMO_COLON_ROOT": str(root)})
    recipe.data.split = list(settings.train)  # the demo's sequences, whatever the recipe names
    recipe.data.options["size"] = [settings.size, settings.size]
    return recipe


def _measure(model, root: Path, settings: DemoSettings, pairs: torch.Tensor, trajectory_images: torch.Tensor):
    """What the report shows of one model, before or after adaptation: ``(metrics, depth maps, trajectory)``."""
    metrics = evaluate_model(model, root, settings.test, (settings.size, settings.size),
                             clip_frames=settings.clip_frames, progress=settings.progress)
    return metrics, _depth_maps(model, pairs), _chain(model, trajectory_images)


def run_demo(settings: DemoSettings, echo: Callable[[str], None] = print) -> Dict[str, Any]:
    """Run the whole demo (module docstring); returns ``{"before", "after", "rows", "report", "seconds"}``."""
    import geoadapt
    from .eval.loading import pick_device
    from .recipe import build_backbone
    from .train import Trainer

    started = time.time()
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    root = render_demo_data(settings.cache, settings.sequences, settings.frames, settings.size,
                            progress=settings.progress)
    device = pick_device(settings.device)
    recipe = _demo_recipe(settings, root, device)
    run_dir = out / "run"
    if (run_dir / "checkpoint.pt").exists():
        raise FileExistsError(f"{run_dir} holds an earlier demo run; choose another --out or delete it")

    echo(f"zero-shot evaluation of {recipe.backbone.name} ({recipe.backbone.pretrained}) on {', '.join(settings.test)}")
    base = build_backbone(recipe.backbone).to(device)  # the recipe's backbone and weights, without its adapters
    frames, pairs = _test_frames(root, settings.test, settings.depth_frames)
    pairs = pairs.to(device)
    trajectory_images, trajectory_gt = _sequence_frames(root, settings.test[0], 2 * settings.clip_frames)
    trajectory_images = trajectory_images.to(device)
    before, depth_before, trajectory_before = _measure(base, root, settings, pairs, trajectory_images)
    del base

    trainer = Trainer(recipe, run_dir, progress=settings.progress, overwrite=True)  # each demo run starts afresh
    model = trainer.model

    echo(f"adapting with {recipe.name} ({trainer.total_steps} steps) on {', '.join(settings.train)}")
    history = trainer.fit()
    echo(f"evaluating the adapted model on {', '.join(settings.test)}")
    after, depth_after, trajectory_after = _measure(model, root, settings, pairs, trajectory_images)

    figures = _save_depth_figures(out, frames, depth_before, depth_after)
    trajectory_png = _save_trajectory(out / "trajectory.png", settings.test[0], trajectory_gt, trajectory_before,
                                      trajectory_after)
    loss_png = _save_loss_curve(out / "loss.png", history)
    (out / "results_before.json").write_text(json.dumps(before, indent=2, default=str))
    (out / "results_after.json").write_text(json.dumps(after, indent=2, default=str))
    rows = comparison_rows(before, after)
    table = format_comparison(rows)
    seconds = time.time() - started
    lines = [
        "# geoadapt demo: ColonAdapter on the bundled dust3r_mini", "",
        f"- model: {recipe.backbone.name} (pretrained: {recipe.backbone.pretrained}), adapters: "
        + ", ".join(f"{a.name} {a.options}" for a in recipe.adapters),
        f"- adaptation: recipe {recipe.name}, {trainer.total_steps} steps, objective {recipe.objective.name}"
        + (f" with {' '.join(POSE_ALIGNMENT)}" if settings.pose_alignment else "") + f", device {device}",
        f"- data: rendered synthetic colon at {settings.size} px, {settings.frames} frames per sequence, cached in "
        f"{root}; train {list(settings.train)}, test {list(settings.test)}; seeds {settings.sequences}",
        f"- depth: per-frame median scaling, cap {before['protocols']['depth'].get('settings', {})}",
        f"- pose: clips of {settings.clip_frames} frames, chained pair poses (Procrustes), Sim(3)-aligned",
        f"- wall time: {seconds:.0f} s", "",
        "## Before / after (held-out sequences)", "", table, "",
        "## Depth", "", *[f"![{p.stem}]({p.name})" for p in figures], "",
        "## Trajectory", "", f"![trajectory]({trajectory_png.name})", "",
        "## Adaptation losses", "", f"![loss]({loss_png.name})", "",
        f"Full results: results_before.json, results_after.json; the training run: {run_dir.name}/ "
        "(adapters.safetensors, train_log.jsonl).", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return {"before": before, "after": after, "rows": rows, "table": table, "report": report, "seconds": seconds}
