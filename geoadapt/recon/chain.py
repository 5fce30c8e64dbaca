"""Chaining per-window reconstructions into one world by Sim(3) on the frames consecutive windows share.

A long sequence is reconstructed window by window (pairs + global alignment, or one pass of a multi-view model
on a chunk of frames, as VGGT-Long does); each window's scene has its own frame and scale. The weighted
similarity (Umeyama, weights ``log conf``) that best maps the shared frames' points of the new window onto where
earlier windows put them places the whole window in the world; shared frames keep their earlier estimate. Only the
last window's frames are held, so memory does not grow with the sequence.

Every link is reported (:class:`ChainLink`): its scale and the residual of the shared frames' points after the
fit, relative to their depth. A large residual marks where the trajectory is unreliable (a fast motion, a blurred
or featureless stretch, a window whose alignment failed).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import torch

from ..geometry import similarity_matrix, umeyama

__all__ = ["WindowScene", "ChainLink", "WindowChain", "links_summary"]


@dataclass
class WindowScene:
    """The frames of one window reconstructed in one frame of their own (any scale).

    Attributes:
        world_from_cam: ``[S, 4, 4]`` rigid camera-to-world poses.
        depth: ``[S, H, W]`` z-depth; focal: ``[S]`` pixels (principal point at the image centre).
        points: ``[S, H, W, 3]`` world points of every pixel; conf: ``[S, H, W]`` their confidence (>= 1 counts).

    A :class:`~geoadapt.recon.Reconstruction` has these attributes too and may be chained directly.
    """

    world_from_cam: torch.Tensor
    depth: torch.Tensor
    focal: torch.Tensor
    points: torch.Tensor
    conf: torch.Tensor

    def frames(self, index: slice) -> "WindowScene":
        """The scene of the frames ``index`` only."""
        return WindowScene(self.world_from_cam[index], self.depth[index], self.focal[index], self.points[index],
                           self.conf[index])

    @staticmethod
    def concatenate(scenes: Sequence["WindowScene"]) -> "WindowScene":
        """One scene of the frames of ``scenes``, in order."""
        return WindowScene(*(torch.cat([getattr(s, name) for s in scenes])
                             for name in ("world_from_cam", "depth", "focal", "points", "conf")))


@dataclass
class ChainLink:
    """How one window was attached to the frames placed before it.

    Attributes:
        window: the window's number; start, stop: its frames ``start .. stop - 1`` (sequence positions).
        shared: frames it shares with those already placed (0 for the first window).
        scale: the scale of the fitted similarity (window units to world units).
        residual: weighted RMS distance between the shared frames' two estimates after the fit, divided by their
            median depth (0 for the first window): above a few percent the link is unreliable.
    """

    window: int
    start: int
    stop: int
    shared: int
    scale: float
    residual: float

    def to_dict(self) -> Dict[str, float]:
        return asdict(self)


class WindowChain:
    """Places windows one after another in one world (module docstring).

    Args:
        fit_stride: pixel stride of the points the similarity is fitted on (the fit needs far fewer than all).

    Example (two windows of an exact 8-frame scene, frames 0..4 and 3..7; the second shares frames 3 and 4):
        >>> import torch
        >>> from geoadapt.recon import make_pair_graph, synthetic_scene
        >>> truth = synthetic_scene(8, make_pair_graph(8, "swin-1"), height=10, width=12, focal=10.0, seed=1)
        >>> scene = WindowScene(truth.world_from_cam.float(), truth.depth.float(), truth.focal.float(),
        ...                     truth.points.float(), torch.full_like(truth.depth.float(), 3.0))
        >>> chain = WindowChain()
        >>> fresh, link, _ = chain.add(0, scene.frames(slice(0, 5)))
        >>> fresh, link, _ = chain.add(3, scene.frames(slice(3, 8)))   # fresh: frames 5..7
        >>> fresh.world_from_cam.shape[0], link.shared, link.residual < 1e-4
        (3, 2, True)
    """

    def __init__(self, fit_stride: int = 2) -> None:
        self.fit_stride = fit_stride
        self.placed_until = 0
        self.windows = 0
        self.held: Optional[Tuple[int, torch.Tensor, torch.Tensor]] = None  # start, points, conf (strided)

    def _strided(self, tensor: torch.Tensor) -> torch.Tensor:
        return tensor[:, ::self.fit_stride, ::self.fit_stride]

    def add(self, start: int, scene: WindowScene) -> Tuple[WindowScene, ChainLink, torch.Tensor]:
        """Attach the window whose first frame is sequence position ``start``.

        Returns:
            ``(fresh, link, world_from_window)``: the scene of the frames this window places first (positions
            ``placed_until .. start + S - 1``) in world coordinates, the link report, and the ``[4, 4]``
            similarity from the window's frame to the world.

        Raises:
            ValueError: the window leaves a gap after the frames placed so far, or shares no frame with them.
        """
        if not isinstance(scene, WindowScene):
            scene = WindowScene(scene.world_from_cam, scene.depth, scene.focal, scene.points, scene.conf)
        count = int(scene.world_from_cam.shape[0])
        stop = start + count
        held_start = self.held[0] if self.held is not None else 0
        if self.placed_until and not held_start <= start < self.placed_until < stop:
            raise ValueError(f"window {self.windows} (frames {start}..{stop - 1}) must share at least one frame with "
                             f"the previous window (frames {held_start}..{self.placed_until - 1}) and add at least one")
        if self.held is None:
            scale, similarity, residual, shared = 1.0, torch.eye(4, dtype=scene.points.dtype,
                                                                 device=scene.points.device), 0.0, 0
        else:
            shared = self.placed_until - start
            scale, similarity, residual = self._fit(start, scene.frames(slice(0, shared)))
        fresh = _moved(scene.frames(slice(self.placed_until - start, count)), similarity, scale)
        link = ChainLink(self.windows, start, stop, shared, scale, residual)
        moved_points = self._strided(scene.points) @ similarity[:3, :3].T + similarity[:3, 3]
        if self.held is not None:  # shared frames keep their earlier estimate
            moved_points[:shared] = self.held[1][start - self.held[0]:]
        self.held = (start, moved_points, self._strided(scene.conf))
        self.placed_until, self.windows = stop, self.windows + 1
        return fresh, link, similarity

    def _fit(self, start: int, shared: WindowScene) -> Tuple[float, torch.Tensor, float]:
        held_start, held_points, held_conf = self.held
        target = held_points[start - held_start:]
        source = self._strided(shared.points)
        weights = torch.minimum(self._strided(shared.conf), held_conf[start - held_start:]).log().clamp_min(1e-6)
        scale, rotation, translation = umeyama(source.reshape(1, -1, 3), target.reshape(1, -1, 3),
                                               weights.reshape(1, -1))
        similarity = similarity_matrix(scale, rotation, translation)[0]
        moved = source @ similarity[:3, :3].T + similarity[:3, 3]
        distance = (moved - target).square().sum(-1)
        rms = (distance * weights).sum() / weights.sum()
        reference = (scale[0] * shared.depth).abs().median().clamp_min(1e-12)
        return float(scale[0]), similarity, float(rms.sqrt() / reference)

    def state(self) -> Dict[str, torch.Tensor]:
        """What a later window needs (for resuming a stopped run): :meth:`load_state` restores it."""
        start, points, conf = self.held
        return {"held_start": torch.tensor(start), "held_points": points, "held_conf": conf,
                "placed_until": torch.tensor(self.placed_until), "windows": torch.tensor(self.windows)}

    def load_state(self, state: Dict[str, torch.Tensor]) -> None:
        self.held = (int(state["held_start"]), torch.as_tensor(state["held_points"]),
                     torch.as_tensor(state["held_conf"]))
        self.placed_until, self.windows = int(state["placed_until"]), int(state["windows"])


def _moved(scene: WindowScene, similarity: torch.Tensor, scale: float) -> WindowScene:
    """``scene`` under the similarity: poses stay rigid (the scale goes into depth), points move."""
    world_from_cam = similarity @ scene.world_from_cam
    world_from_cam[:, :3, :3] /= scale
    points = scene.points @ similarity[:3, :3].T + similarity[:3, 3]
    return WindowScene(world_from_cam, scale * scene.depth, scene.focal, points, scene.conf)


def links_summary(links: List[ChainLink], threshold: float) -> Dict[str, object]:
    """The links as JSON, with the windows whose residual exceeds ``threshold`` listed as unreliable."""
    residuals = [link.residual for link in links[1:]]
    return {"threshold": threshold, "max_residual": max(residuals, default=0.0),
            "unreliable": [link.window for link in links if link.residual > threshold],
            "links": [link.to_dict() for link in links]}
