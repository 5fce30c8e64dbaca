"""Chaining per-window reconstructions into one world by Sim(3) on the frames consecutive windows share.

A long sequence is reconstructed window by window (pairs + global alignment, or one pass of a multi-view model
on a chunk of frames, as VGGT-Long does); each window's scene has its own frame and scale. The weighted
similarity that maps the shared frames' points of the new window onto where earlier windows put them places the
whole window in the world; shared frames keep their earlier estimate. Its scale is the weighted median ratio of the
shared frames' two depths, per pixel: the least-squares (Umeyama) scale shrinks towards 0 as the two estimates
disagree, and over hundreds of links that bias compounds until the trajectory collapses to a point. Rotation and
translation are Umeyama's with that scale (weights ``log conf``). Even so a window's scale drifts wherever the
model's views disagree on it (a weak model on a forward-moving video shrinks every window end to end), and the
drift compounds link by link; ``scale="depth"`` instead places every window at the scale of the model's own
single-view depth of its frames (:attr:`WindowScene.reference`), which does not accumulate. A link whose fit is
not finite places the window by its first shared camera instead. Only the last window's frames are held, so memory does not grow with the
sequence.

Every link is reported (:class:`ChainLink`): its scale and the residual of the shared frames' points after the
fit, relative to their depth. A large residual marks where the trajectory is unreliable (a fast motion, a blurred
or featureless stretch, a window whose alignment failed).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import torch

from ..checks import check_choice
from ..geometry import similarity_matrix, umeyama

__all__ = ["WindowScene", "ChainLink", "WindowChain", "links_summary", "CHAIN_SCALES"]

CHAIN_SCALES = ("shared", "depth")
"""How a link's scale is set: from the shared frames' depths (drift accumulates), or from the window's ``reference``."""


@dataclass
class WindowScene:
    """The frames of one window reconstructed in one frame of their own (any scale).

    Attributes:
        world_from_cam: ``[S, 4, 4]`` rigid camera-to-world poses.
        depth: ``[S, H, W]`` z-depth; focal: ``[S]`` pixels (principal point at the image centre).
        points: ``[S, H, W, 3]`` world points of every pixel; conf: ``[S, H, W]`` their confidence (>= 1 counts).
        reference: window units per model unit: the median ratio of the window's depth to the model's own
            single-view depth of its frames (1 for a multi-view model's chunk, which is in model units).

    A :class:`~geoadapt.recon.Reconstruction` has these attributes too and may be chained directly.
    """

    world_from_cam: torch.Tensor
    depth: torch.Tensor
    focal: torch.Tensor
    points: torch.Tensor
    conf: torch.Tensor
    reference: float = 1.0

    def frames(self, index: slice) -> "WindowScene":
        """The scene of the frames ``index`` only."""
        return WindowScene(self.world_from_cam[index], self.depth[index], self.focal[index], self.points[index],
                           self.conf[index], self.reference)

    @staticmethod
    def concatenate(scenes: Sequence["WindowScene"]) -> "WindowScene":
        """One scene of the frames of ``scenes``, in order."""
        return WindowScene(*(torch.cat([getattr(s, name) for s in scenes])
                             for name in ("world_from_cam", "depth", "focal", "points", "conf")), scenes[0].reference)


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
        scale: ``"shared"``: each link's scale from the shared frames' depths; ``"depth"``: from the windows'
            ``reference`` (the world keeps the first window's units), so scale drift does not accumulate.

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

    def __init__(self, fit_stride: int = 2, scale: str = "shared") -> None:
        check_choice(scale, "scale", CHAIN_SCALES)
        self.fit_stride, self.scale = fit_stride, scale
        self.first_reference = 1.0
        self.placed_until = 0
        self.windows = 0
        self.held: Optional[_Held] = None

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
            scene = WindowScene(scene.world_from_cam, scene.depth, scene.focal, scene.points, scene.conf,
                                getattr(scene, "reference", 1.0))
        count = int(scene.world_from_cam.shape[0])
        stop = start + count
        held_start = self.held.start if self.held is not None else 0
        if self.placed_until and not held_start <= start < self.placed_until < stop:
            raise ValueError(f"window {self.windows} (frames {start}..{stop - 1}) must share at least one frame with "
                             f"the previous window (frames {held_start}..{self.placed_until - 1}) and add at least one")
        if self.held is None:
            self.first_reference = float(scene.reference)
            scale, similarity, residual, shared = 1.0, torch.eye(4, dtype=scene.points.dtype,
                                                                 device=scene.points.device), 0.0, 0
        else:
            shared = self.placed_until - start
            scale, similarity, residual = self._fit(start, scene.frames(slice(0, shared)))
        moved = _moved(scene, similarity, scale)
        fresh = moved.frames(slice(self.placed_until - start, count))
        link = ChainLink(self.windows, start, stop, shared, scale, residual)
        held = _Held(start, self._strided(moved.points), self._strided(scene.conf), self._strided(moved.depth),
                     moved.world_from_cam)
        if self.held is not None:  # shared frames keep their earlier estimate
            for name in ("points", "depth", "world_from_cam"):
                getattr(held, name)[:shared] = getattr(self.held, name)[start - self.held.start:]
        self.held = held
        self.placed_until, self.windows = stop, self.windows + 1
        return fresh, link, similarity

    def _fit(self, start: int, shared: WindowScene) -> Tuple[float, torch.Tensor, float]:
        held = self.held.frames_from(start)
        source = self._strided(shared.points)
        finite = torch.isfinite(source).all(-1) & torch.isfinite(held.points).all(-1)
        weights = torch.minimum(self._strided(shared.conf), held.conf).log().clamp_min(1e-6) * finite
        if self.scale == "depth":
            ratio = torch.tensor(self.first_reference / shared.reference, dtype=source.dtype)
        else:
            ratio = _weighted_median_ratio(held.depth, self._strided(shared.depth), weights)
        similarity = torch.full((4, 4), float("nan"), dtype=source.dtype)
        source, target = source.nan_to_num(), held.points.nan_to_num()
        if int(finite.sum()) >= 3 and bool(torch.isfinite(ratio)):
            scale, rotation, translation = umeyama(source.reshape(1, -1, 3), target.reshape(1, -1, 3),
                                                   weights.reshape(1, -1), scale=ratio.reshape(1))
            similarity = similarity_matrix(scale, rotation, translation)[0]
        if not bool(torch.isfinite(similarity).all()):  # by the first shared camera, at the depth ratio (or 1)
            ratio = ratio if bool(torch.isfinite(ratio)) else torch.ones_like(ratio)
            scaling = torch.diag(torch.stack([ratio, ratio, ratio, torch.ones_like(ratio)]))
            similarity = held.world_from_cam[0] @ scaling @ torch.linalg.inv(shared.world_from_cam[0])
        moved = source @ similarity[:3, :3].T + similarity[:3, 3]
        distance = (moved - target).square().sum(-1)
        rms = (distance * weights).sum() / weights.sum() if bool(finite.any()) else torch.tensor(float("inf"))
        reference = (ratio * shared.depth).abs().median().clamp_min(1e-12)
        return float(ratio), similarity, float(rms.sqrt() / reference)

    def state(self) -> Dict[str, torch.Tensor]:
        """What a later window needs (for resuming a stopped run): :meth:`load_state` restores it."""
        held = self.held
        return {"held_start": torch.tensor(held.start), "held_points": held.points, "held_conf": held.conf,
                "held_depth": held.depth, "held_world_from_cam": held.world_from_cam,
                "placed_until": torch.tensor(self.placed_until), "windows": torch.tensor(self.windows),
                "first_reference": torch.tensor(self.first_reference, dtype=torch.float64)}

    def load_state(self, state: Dict[str, torch.Tensor]) -> None:
        missing = sorted({"held_start", "held_points", "held_conf", "held_depth", "held_world_from_cam",
                          "placed_until", "windows", "first_reference"} - set(state))
        if missing:
            raise ValueError(f"the chain state lacks {missing} (written by an older geoadapt?); start the run again "
                             "in a new folder")
        self.held = _Held(int(state["held_start"]), *(torch.as_tensor(state[f"held_{name}"]) for name in
                                                      ("points", "conf", "depth", "world_from_cam")))
        self.placed_until, self.windows = int(state["placed_until"]), int(state["windows"])
        self.first_reference = float(state["first_reference"])


@dataclass
class _Held:
    """The last window's frames in world coordinates, strided: what the next window is fitted to."""

    start: int
    points: torch.Tensor          # [S, h, w, 3]
    conf: torch.Tensor            # [S, h, w]
    depth: torch.Tensor           # [S, h, w], world units
    world_from_cam: torch.Tensor  # [S, 4, 4]

    def frames_from(self, start: int) -> "_Held":
        first = start - self.start
        return _Held(start, self.points[first:], self.conf[first:], self.depth[first:], self.world_from_cam[first:])


def _weighted_median_ratio(numerator: torch.Tensor, denominator: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """The weighted median of ``numerator / denominator`` over the pixels where both are positive and finite (all
    weighted alike where no weight is positive)."""
    valid = (numerator > 0) & (denominator > 0) & torch.isfinite(numerator) & torch.isfinite(denominator)
    weights = weights if bool((weights[valid] > 0).any()) else torch.ones_like(weights)
    if not bool(valid.any()):
        return torch.tensor(float("nan"), dtype=numerator.dtype)
    log_ratio = (numerator[valid] / denominator[valid]).log()
    order = log_ratio.argsort()
    cumulative = weights[valid][order].cumsum(0)
    middle = torch.searchsorted(cumulative, cumulative[-1] / 2).clamp(max=len(order) - 1)
    return log_ratio[order][middle].exp()


def _moved(scene: WindowScene, similarity: torch.Tensor, scale: float) -> WindowScene:
    """``scene`` under the similarity: poses stay rigid (the scale goes into depth), points move."""
    world_from_cam = similarity @ scene.world_from_cam
    world_from_cam[:, :3, :3] /= scale
    points = scene.points @ similarity[:3, :3].T + similarity[:3, 3]
    return WindowScene(world_from_cam, scale * scene.depth, scene.focal, points, scene.conf)


def links_summary(links: List[ChainLink], threshold: float) -> Dict[str, object]:
    """The links as JSON, with the windows whose residual exceeds ``threshold`` (or is not finite) listed as
    unreliable; a residual that is not finite (no shared point could be compared) is written as null."""
    residuals = [link.residual for link in links[1:] if math.isfinite(link.residual)]
    rows = [dict(link.to_dict(), residual=link.residual if math.isfinite(link.residual) else None) for link in links]
    return {"threshold": threshold, "max_residual": max(residuals, default=0.0),
            "unreliable": [link.window for link in links if not link.residual <= threshold],
            "links": rows}
