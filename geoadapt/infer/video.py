"""Whole-video reconstruction in bounded memory: windows of frames aligned, chained by Sim(3), written, released.

``align="windowed"``: keyframes are gathered into windows of ``window`` frames that share ``overlap`` frames with
the previous window; each window is reconstructed by the model (:func:`geoadapt.predict.predict_window`:
pairs + global alignment for pair models, one pass for multi-view models), chained onto the frames placed so far
(:class:`geoadapt.recon.WindowChain`), its new frames written to disk, and released. Only one window of frames is
in memory at once, so peak memory does not grow with the video's length. The last window ends at the last frame
(it may share more than ``overlap`` frames). ``align="global"``: all keyframes form one window (short clips).

Output folder (as ``geoadapt infer --align none``, plus ``windows/`` and ``chain.json``)::

    depth/<frame>.npy  depth/<frame>.png  conf/<frame>.npy   per keyframe, at the frame's resolution
    records/<frame>.npz      pose, focal and the frame's cloud sample (camera frame)
    windows/<number>.npz     the chain state after each window: the resume marker, written last
    poses_tum.txt  intrinsics.json  cloud.ply (fused, voxel-downsampled, coloured)  trajectory.png
    chain.json               each window's link: shared frames, scale, residual; windows over the threshold
    run.json                 the settings (a folder made with others is refused)

Resuming (``resume=True``): the frames are decoded again in order (keyframe selection is deterministic), but the
windows with a marker are not predicted again; the chain continues from the last marker.
"""

from __future__ import annotations

import warnings
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Deque, Dict, List, Optional, Tuple

import numpy as np
import torch

from ..checks import check_choice, check_in_range
from ..predict import Framing, WindowSettings, fit_images, plan_framing, predict_window
from ..files import naming_full_disk
from ..geometry import depth_to_points, intrinsics_from_focal
from ..recon import CHAIN_SCALES, ChainLink, WindowChain, links_summary
from .cloud import VoxelCloud
from .frames import FrameSource, readable_frames
from .keyframes import KeyframeSelector
from .pipeline import FrameWriter, check_run_settings, intrinsics_summary, save_npz_atomic
from .writers import write_json_atomic, write_trajectory_plot, write_tum

__all__ = ["ALIGN_MODES", "VideoSettings", "reconstruct_video"]

ALIGN_MODES = ("global", "windowed")


@dataclass
class VideoSettings:
    """How a video is cut into windows and chained (what ``--align``, ``--window``, ... set).

    Attributes:
        align: ``"windowed"`` or ``"global"`` (one window of every keyframe; at most ``max_global_frames``).
        window, overlap: frames per window, and frames shared by consecutive windows.
        min_motion: keyframe threshold (:class:`~geoadapt.infer.keyframes.KeyframeSelector`; 0 keeps every frame).
        residual_threshold: a link whose residual exceeds it is listed as unreliable in chain.json.
        chain_scale: ``"depth"`` (each window at the scale of the model's single-view depth; see
            :class:`~geoadapt.recon.WindowChain`) or ``"shared"`` (each link's scale from the shared frames; scale
            drift accumulates, and over a long video of a weak model the trajectory shrinks to a point).
        voxel: the cloud's voxel edge as a fraction of the first frame's median point distance from its camera.
        max_global_frames: the most frames ``global`` holds at once.
        pairs: the alignment of pair models' windows.
    """

    align: str = "windowed"
    window: int = 16
    overlap: int = 4
    min_motion: float = 0.0
    residual_threshold: float = 0.05
    chain_scale: str = "depth"
    voxel: float = 0.01
    max_global_frames: int = 200
    pairs: Optional[WindowSettings] = None

    def __post_init__(self) -> None:
        check_choice(self.align, "align", ALIGN_MODES)
        check_choice(self.chain_scale, "chain_scale", CHAIN_SCALES)
        check_in_range(self.window, "window", low=2)
        check_in_range(self.overlap, "overlap", low=1, high=self.window - 1)
        check_in_range(self.voxel, "voxel", low=0, low_inclusive=False)
        self.pairs = self.pairs or WindowSettings()

    @property
    def frames_per_window(self) -> int:
        return self.max_global_frames if self.align == "global" else self.window

    def to_dict(self) -> Dict[str, Any]:
        return asdict(self)


@dataclass
class _Keyframe:
    position: int      # in the recording
    name: str
    image: torch.Tensor  # [3, h, w] model input


class _VideoRun:
    """The state of one reconstruction: the chain, the window being filled, the writer."""

    def __init__(self, model, source: FrameSource, out: Path, framing: Framing, settings: VideoSettings,
                 writer: FrameWriter, device: torch.device) -> None:
        self.model, self.source, self.out, self.framing = model, source, out, framing
        self.settings, self.writer, self.device = settings, writer, device
        self.chain = WindowChain(scale=settings.chain_scale)
        self.window_count = 0          # windows placed (predicted now or found on disk)
        self.done_windows = 0          # windows found on disk (not predicted again)
        self.placed = 0                # keyframes placed
        self.keyframes = 0             # keyframes seen
        self.buffer: Deque[_Keyframe] = deque(maxlen=settings.frames_per_window)
        self.names: List[str] = []     # placed keyframes, in order
        (out / "windows").mkdir(parents=True, exist_ok=True)

    def resume(self) -> None:
        """Load the chain state of the windows already on disk (consecutive from 0)."""
        while (path := self.out / "windows" / f"{self.done_windows:06d}.npz").is_file():
            with np.load(path) as record:
                state = {key: torch.from_numpy(record[key]) for key in record.files if key != "names"}
                self.names.extend(str(name) for name in record["names"])
            self.done_windows += 1
        if self.done_windows:
            self.chain.load_state(state)

    def add(self, keyframe: _Keyframe) -> None:
        self.buffer.append(keyframe)
        self.keyframes += 1
        step = self.settings.window - self.settings.overlap
        if self.settings.align == "global":
            if self.keyframes > self.settings.max_global_frames:
                raise ValueError(f"--align global holds every frame at once and {self.source.path} has more than "
                                 f"{self.settings.max_global_frames} (keyframes); use --align windowed")
        elif self.keyframes == self.settings.window or (self.placed and self.keyframes - self.placed == step):
            self.place_window()

    def finish(self) -> None:
        """Place the frames left after the last full window (the last window ends at the last keyframe)."""
        if self.keyframes < 2:
            raise ValueError(f"{self.source.path}: {self.keyframes} readable keyframe(s); at least 2 are needed")
        if self.settings.align == "windowed" and self.keyframes < self.settings.window:
            warnings.warn(f"{self.source.path}: {self.keyframes} keyframes, fewer than one window "
                          f"({self.settings.window}): aligned as one window", stacklevel=3)
        if self.keyframes > self.placed:
            self.place_window()

    def place_window(self) -> None:
        frames = list(self.buffer)
        start = self.keyframes - len(frames)
        fresh_frames = frames[self.placed - start:]
        if self.window_count >= self.done_windows:
            self._predict_and_write(start, frames, fresh_frames)
        self.placed = self.keyframes
        self.window_count += 1

    def _predict_and_write(self, start: int, frames: List[_Keyframe], fresh_frames: List[_Keyframe]) -> None:
        images = torch.stack([frame.image for frame in frames]).to(self.device)
        scene = predict_window(self.model, images, self.settings.pairs)
        fresh, link, _ = self.chain.add(start, _to_cpu(scene))
        names = [frame.name for frame in fresh_frames]
        with naming_full_disk(f"the outputs of window {self.window_count} (frames {names[0]}..{names[-1]}) in "
                              f"{self.out}"):
            self._write(fresh, link, fresh_frames, names)

    def _write(self, fresh, link: ChainLink, fresh_frames: List[_Keyframe], names: List[str]) -> None:
        self.writer.write_maps(names, fresh.depth, fresh.conf)
        height, width = self.framing.target
        cam_points = depth_to_points(fresh.depth, intrinsics_from_focal(fresh.focal, height, width))
        for k, frame in enumerate(fresh_frames):
            save_npz_atomic(self.out / "records" / f"{frame.name}.npz", position=np.int64(frame.position),
                            pose=fresh.world_from_cam[k].double().numpy(), focal=np.float64(fresh.focal[k]),
                            **self.writer.cloud_sample(frame.image, cam_points[k], fresh.conf[k]))
        state = {key: value.numpy() for key, value in self.chain.state().items()}
        save_npz_atomic(self.out / "windows" / f"{self.window_count:06d}.npz", names=np.array(names),
                        link=np.array([link.shared, link.scale, link.residual]), link_start=np.int64(link.start),
                        **state)
        self.names.extend(names)


def _to_cpu(scene):
    """The window's scene on the CPU, where the chain and the writers work (one window, so this stays small)."""
    return type(scene)(*(getattr(scene, name).detach().cpu() for name in
                         ("world_from_cam", "depth", "focal", "points", "conf")), scene.reference)


def _read_links(out: Path, count: int) -> List[ChainLink]:
    """Every window's link, from the window records (those predicted now and those found on resuming)."""
    links = []
    for number in range(count):
        with np.load(out / "windows" / f"{number:06d}.npz") as record:
            shared, scale, residual = record["link"].tolist()
            start = int(record["link_start"])
            links.append(ChainLink(number, start, int(record["placed_until"]), int(shared), scale, residual))
    return links


def _assemble(out: Path, source: FrameSource, framing: Framing, names: List[str], settings: VideoSettings,
              window_count: int) -> Dict[str, Any]:
    """Trajectory, intrinsics, fused cloud, plot and chain report from the records of the placed frames."""
    poses, focals, positions = [], [], []
    with VoxelCloud(settings.voxel * _first_frame_distance(out / "records" / f"{names[0]}.npz"), folder=out) as cloud:
        for name in names:
            with np.load(out / "records" / f"{name}.npz") as record:
                pose, points = record["pose"], record["points"].astype(np.float64)
                keep = np.isfinite(points).all(-1)
                cloud.add(points[keep] @ pose[:3, :3].T + pose[:3, 3], record["colours"][keep])
                poses.append(pose)
                focals.append(float(record["focal"]))
                positions.append(int(record["position"]))
        cloud_points = cloud.write_ply(out / "cloud.ply")
    world_from_cam = np.stack(poses)
    timestamps = [p / source.fps for p in positions] if source.fps else positions
    write_tum(out / "poses_tum.txt", timestamps, world_from_cam)
    write_trajectory_plot(out / "trajectory.png", world_from_cam[:, :3, 3],
                          title=f"{source.path.name}: camera path ({settings.align})")
    write_json_atomic(out / "intrinsics.json", intrinsics_summary(
        framing, source.size, names, focals, None, f"{settings.align} alignment (focal shared within a window for "
        "pair models), principal point at the centre"))
    report = links_summary(_read_links(out, window_count), settings.residual_threshold)
    write_json_atomic(out / "chain.json", report)
    return {"frames": len(names), "points": cloud_points, "windows": window_count,
            "unreliable_windows": report["unreliable"]}


def _first_frame_distance(record_path: Path) -> float:
    """The median distance of the first frame's points from its camera: the unit of the cloud's voxel."""
    with np.load(record_path) as record:
        points = record["points"].astype(np.float64)
    distance = np.linalg.norm(points[np.isfinite(points).all(-1)], axis=-1)
    return max(float(np.median(distance)) if len(distance) else 1.0, 1e-12)


def reconstruct_video(model: torch.nn.Module, source: FrameSource, out: Path, *, image_size: Tuple[int, int],
                      settings: Optional[VideoSettings] = None, framing_mode: str = "crop",
                      points_per_frame: int = 4096, resume: bool = False, device: Optional[torch.device] = None,
                      progress: bool = True, description: str = "") -> Dict[str, Any]:
    """Reconstruct a whole recording window by window and write the outputs of the module docstring into ``out``.

    Args:
        model: a pair backbone, or a multi-view one (``model.multi_view``), in eval mode.
        source: the opened frames (:func:`geoadapt.infer.frames.open_frames`).
        out: the output folder.
        image_size: model input ``(h, w)``; framing_mode: ``"crop"`` or ``"pad"``.
        settings: windows, keyframes, chaining (:class:`VideoSettings`; default windowed, 16 frames, overlap 4).
        points_per_frame: about how many points each frame adds to the cloud before voxel downsampling.
        resume: continue a stopped run in ``out`` (without it, a folder holding windows is refused).
        description: the model's description, recorded in ``run.json``.

    Returns:
        ``{"frames", "points", "windows", "predicted_windows", "unreliable_windows"}``.

    Raises:
        ValueError: fewer than 2 readable keyframes, ``global`` on too many frames, a folder of another run, or
            windows on disk without ``resume``.
    """
    from tqdm import tqdm

    settings = settings or VideoSettings()
    out = Path(out)
    device = device or next(model.parameters()).device
    framing = plan_framing(source.size, tuple(image_size), framing_mode)
    if not resume and any((out / "windows").glob("*.npz")):
        raise ValueError(f"output folder {out} holds windows of an earlier run: pass --resume (resume=True) to "
                         "continue it, or use another --out")
    check_run_settings(out, {"input": str(source.path), "frames": len(source), "image_size": list(image_size),
                             "framing": framing_mode, "model": description, "points_per_frame": points_per_frame,
                             "video": settings.to_dict()})
    run = _VideoRun(model, source, out, framing, settings, FrameWriter(out, framing, None, points_per_frame), device)
    run.resume()
    selector = KeyframeSelector(settings.min_motion)
    bar = tqdm(total=len(source), desc=f"infer ({settings.align})", unit="frame", disable=not progress)
    for position, name, frame in readable_frames(source):
        if selector.keep(frame):
            image = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).float()
            run.add(_Keyframe(position, name, fit_images(image, tuple(image_size), framing_mode)[0]))
        bar.update(1)
    bar.close()
    run.finish()
    with naming_full_disk(f"the cloud, poses, intrinsics and chain report in {out} (every window's outputs are "
                          "written)"):
        summary = _assemble(out, source, framing, run.names, settings, run.window_count)
    summary["predicted_windows"] = run.window_count - run.done_windows
    return summary
