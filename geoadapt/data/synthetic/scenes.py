"""Generic textured scenes for pretraining: rooms, corridors and round tunnels with boxes, spheres and panels, lit
by lamps fixed in the world.

Layouts: ``room`` (an open box, views around a target, one lamp), ``corridor`` (a long narrow box) and ``tunnel`` (a
straight round pipe), the last two seen while moving forward along them, as real pretraining sets (driving,
walking, indoor scans) move, and lit by lamps anywhere along them. What makes the colon different stays out: every
layout is richly textured (noise, checkers, stripes), diffuse (Lambertian, no specular) and lit from fixed points
with shadows, so brightness constancy holds between views, where the colon has little texture, wet highlights and
a light that moves with the camera. Rays meet the primitives analytically (slabs, quadratic, plane), so depth is exact.

Units: millimetres. Axes: OpenCV camera (x right, y down, z forward); the world has +y up.

Example:
    >>> scene = render_scene(seed=0, height=64, width=64, num_views=2)
    >>> scene.images.shape, scene.depth.shape, scene.world_from_cam.shape
    ((2, 64, 64, 3), (2, 64, 64), (2, 4, 4))
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from ...checks import check_in_range
from .colon import SyntheticSequence, pinhole_from_fov
from .noise import band_noise_2d, torch_threads

__all__ = ["LAYOUTS", "SceneParams", "sample_scene_params", "render_scene", "SyntheticSceneDataset"]

LAYOUTS = ("room", "corridor", "tunnel")

_NOISE_SIDE = 32
_EPS = 1e-3


@dataclass
class SceneParams:
    """Every setting of one generic scene (lengths in mm, angles in degrees); drawn by ``sample_scene_params``."""

    seed: int
    num_views: int = 2
    layout: str = "room"
    room_size: tuple = (6000.0, 3000.0, 6000.0)  # a tunnel's is (diameter, diameter, length)
    num_boxes: int = 4
    num_spheres: int = 3
    num_panels: int = 2
    fov_deg: float = 70.0
    baseline: float = 0.25
    ambient: float = 0.35
    lamp_power: float = 0.8

    def __post_init__(self) -> None:
        check_in_range(self.num_views, "num_views", 1)
        check_in_range(self.fov_deg, "fov_deg", 10.0, 160.0)
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")
        self.room_size = tuple(float(v) for v in self.room_size)


def sample_scene_params(seed: int, num_views: int = 2, baseline_range: Tuple[float, float] = (0.1, 0.4),
                        layouts: Sequence[str] = ("room",), **overrides: Any) -> SceneParams:
    """Draw every setting of a scene from ``seed``; keyword ``overrides`` replace drawn values.

    ``baseline_range``: the camera step between consecutive views, as a fraction of the distance to the target,
    is drawn uniformly from it. The draw takes the same random number whatever the range, so a scene keeps its
    room, objects and field of view when only the range changes. ``layouts``: the layout is drawn uniformly from
    these, on a random stream of its own, so a room scene is the same whichever layouts are allowed.
    """
    low, high = (float(v) for v in baseline_range)
    if not 0.0 <= low <= high:
        raise ValueError(f"baseline_range must be (low, high) with 0 <= low <= high, got {tuple(baseline_range)}")
    unknown_layouts = [name for name in layouts if name not in LAYOUTS]
    if not layouts or unknown_layouts:
        raise ValueError(f"layouts must be a non-empty list of {LAYOUTS}, got {list(layouts)}")
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[0])
    drawn = dict(
        room_size=(rng.uniform(3000, 8000), rng.uniform(2500, 4000), rng.uniform(3000, 8000)),
        num_boxes=int(rng.integers(2, 7)), num_spheres=int(rng.integers(1, 5)), num_panels=int(rng.integers(0, 4)),
        fov_deg=rng.uniform(45.0, 90.0), baseline=rng.uniform(low, high), ambient=rng.uniform(0.2, 0.45),
        lamp_power=rng.uniform(0.6, 1.0))
    layout_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3,)))
    drawn["layout"] = str(layouts[int(layout_rng.integers(len(layouts)))])
    if drawn["layout"] == "corridor":
        drawn["room_size"] = (layout_rng.uniform(1500, 3500), layout_rng.uniform(2200, 3500),
                              layout_rng.uniform(12000, 30000))
    elif drawn["layout"] == "tunnel":
        diameter = layout_rng.uniform(1500, 4000)
        drawn["room_size"] = (diameter, diameter, layout_rng.uniform(12000, 30000))
    valid = set(SceneParams.__dataclass_fields__)
    unknown = set(overrides) - valid
    if unknown:
        raise TypeError(f"unknown scene parameter(s) {sorted(unknown)}; valid: {sorted(valid)}")
    drawn.update(overrides)
    return SceneParams(seed=seed, num_views=num_views, **drawn)


def _ceiling_lamps(params: SceneParams) -> list:
    """Two to five lamps under the ceiling anywhere along a corridor or a tunnel, behind the walker as often as
    ahead, so brightness says nothing of distance (with one lamp ahead, far was always brighter)."""
    rng = np.random.default_rng(np.random.SeedSequence(params.seed, spawn_key=(4,)))
    sx, sy, sz = params.room_size
    return [[rng.uniform(-sx / 4, sx / 4), 0.9 * sy, rng.uniform(-sz / 2, sz / 2)]
            for _ in range(int(rng.integers(2, 6)))]


def _look_at(position: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """``[4, 4]`` camera-to-world looking from ``position`` at ``target`` (world +y up), rolled by ``roll`` rad."""
    forward = target - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, -1.0, 0.0]))  # camera y points down = world -y
    if np.linalg.norm(right) < 1e-6:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    cos, sin = math.cos(roll), math.sin(roll)
    right, down = cos * right + sin * down, -sin * right + cos * down
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, down, forward], axis=1)
    pose[:3, 3] = position
    return pose


class _Scene:
    """Primitives as tensors, intersected with all rays at once."""

    def __init__(self, params: SceneParams) -> None:
        rng = np.random.default_rng(np.random.SeedSequence(params.seed).spawn(2)[1])
        self.params = params
        sx, sy, sz = params.room_size
        self.room_lo = torch.tensor([-sx / 2, 0.0, -sz / 2])
        self.room_hi = torch.tensor([sx / 2, sy, sz / 2])
        boxes = []
        for _ in range(params.num_boxes):
            half = rng.uniform([150, 150, 150], [0.12 * sx, 0.3 * sy, 0.12 * sz])
            floating = rng.random() < 0.3
            centre = [rng.uniform(-sx / 2 + half[0], sx / 2 - half[0]),
                      rng.uniform(half[1], sy - half[1]) if floating else half[1],
                      rng.uniform(-sz / 2 + half[2], sz / 2 - half[2])]
            boxes.append((centre, half, rng.uniform(0, math.pi)))
        self.box_centre = torch.tensor([b[0] for b in boxes], dtype=torch.float32).reshape(-1, 3)
        self.box_half = torch.tensor(np.array([b[1] for b in boxes]), dtype=torch.float32).reshape(-1, 3)
        angles = torch.tensor([b[2] for b in boxes], dtype=torch.float32)
        cos, sin, zero, one = torch.cos(angles), torch.sin(angles), torch.zeros_like(angles), torch.ones_like(angles)
        self.box_rotation = torch.stack([cos, zero, sin, zero, one, zero, -sin, zero, cos], -1).reshape(-1, 3, 3)
        radius = rng.uniform(150, 0.1 * min(sx, sz), params.num_spheres)
        self.sphere_centre = torch.tensor(np.stack([rng.uniform(-sx / 2 + radius, sx / 2 - radius),
                                                    rng.uniform(radius, np.maximum(radius, sy - radius)),
                                                    rng.uniform(-sz / 2 + radius, sz / 2 - radius)], -1),
                                          dtype=torch.float32).reshape(-1, 3)
        self.sphere_radius = torch.tensor(radius, dtype=torch.float32)
        panels = []
        for _ in range(params.num_panels):
            normal = rng.normal(size=3)
            normal /= np.linalg.norm(normal)
            u = np.cross(normal, rng.normal(size=3))
            u /= np.linalg.norm(u)
            panels.append((rng.uniform(self.room_lo.numpy() * 0.8 + [0, 300, 0], self.room_hi.numpy() * 0.8),
                           normal, u, np.cross(normal, u), rng.uniform(200, 0.15 * min(sx, sz), 2)))
        self.panel_centre = torch.tensor(np.array([p[0] for p in panels]), dtype=torch.float32).reshape(-1, 3)
        self.panel_normal = torch.tensor(np.array([p[1] for p in panels]), dtype=torch.float32).reshape(-1, 3)
        self.panel_u = torch.tensor(np.array([p[2] for p in panels]), dtype=torch.float32).reshape(-1, 3)
        self.panel_v = torch.tensor(np.array([p[3] for p in panels]), dtype=torch.float32).reshape(-1, 3)
        self.panel_half = torch.tensor(np.array([p[4] for p in panels]), dtype=torch.float32).reshape(-1, 2)
        room_lamp = [rng.uniform(-sx / 4, sx / 4), 0.9 * sy, rng.uniform(-sz / 4, sz / 4)]
        self.lamps = torch.tensor([room_lamp] if params.layout == "room" else _ceiling_lamps(params),
                                  dtype=torch.float32)
        # How far a lamp lights: half the room; along a corridor or a tunnel a few of its widths, so it darkens.
        self.light_reach = 0.5 * max(params.room_size) if params.layout == "room" else 2.0 * max(sx, sy)
        # Materials: one per surface id (6 room faces, then boxes, spheres, panels).
        count = 6 + params.num_boxes + params.num_spheres + params.num_panels
        self.colour_a = torch.tensor(rng.uniform(0.1, 0.9, (count, 3)), dtype=torch.float32)
        self.colour_b = torch.tensor(rng.uniform(0.1, 0.9, (count, 3)), dtype=torch.float32)
        self.pattern = torch.tensor(rng.integers(0, 3, count))
        self.period = torch.tensor(rng.uniform(80, 600, count), dtype=torch.float32)
        self.stripe_dir = torch.tensor(rng.normal(size=(count, 3)), dtype=torch.float32)
        self.stripe_dir /= self.stripe_dir.norm(dim=-1, keepdim=True)
        # Periodic noise volume (repeated along z by slices of a periodic 2D field; wraps seamlessly).
        generator = torch.Generator().manual_seed(int(rng.integers(2 ** 31)))
        planes = band_noise_2d(generator, _NOISE_SIDE * _NOISE_SIDE, _NOISE_SIDE, (6.0, 2.5))
        volume = (planes[0] + 0.5 * planes[1]).reshape(_NOISE_SIDE, _NOISE_SIDE, _NOISE_SIDE)
        volume = torch.cat([volume, volume[:1]], 0)
        volume = torch.cat([volume, volume[:, :1]], 1)
        volume = torch.cat([volume, volume[:, :, :1]], 2)
        self.noise = volume[None, None]
        self.noise_scale = torch.tensor(rng.uniform(150, 900, count), dtype=torch.float32)

    def inside_object(self, point: np.ndarray, margin: float = 200.0) -> bool:
        p = torch.tensor(point, dtype=torch.float32)
        local = ((p - self.box_centre)[:, None] @ self.box_rotation)[:, 0]
        in_box = bool(((local.abs() <= self.box_half + margin).all(-1)).any()) if len(self.box_half) else False
        in_sphere = bool(((p - self.sphere_centre).norm(dim=-1) <= self.sphere_radius + margin).any()) \
            if len(self.sphere_radius) else False
        return in_box or in_sphere

    def _walls(self, origin: torch.Tensor, rays: torch.Tensor):
        """Exit of ``rays [N, 3]`` from the room's box, or from a tunnel's pipe (its ends are the box's z faces).

        Returns:
            ``(t [N], normal [N, 3], face [N] long)``: faces 0-5 are the box's, a pipe's wall takes 0-3 by quadrant.
        """
        bound = torch.where(rays > 0, self.room_hi, self.room_lo)
        t_axes = torch.where(rays.abs() > 1e-12, (bound - origin) / rays, torch.full_like(rays, float("inf")))
        t_room, axis = t_axes.min(dim=-1)
        normal = -torch.sign(rays.gather(1, axis[:, None])) * F.one_hot(axis, 3).float()
        face = axis * 2 + (rays.gather(1, axis[:, None])[:, 0] > 0).long()
        if self.params.layout != "tunnel":
            return t_room, normal, face
        radius = 0.5 * float(self.room_hi[0] - self.room_lo[0])
        offset = origin[:, :2] - torch.tensor([0.0, radius])  # from the pipe's axis (x = 0, y = radius, along z)
        a = torch.clamp((rays[:, :2] ** 2).sum(-1), min=1e-12)
        b = (offset * rays[:, :2]).sum(-1)
        c = (offset ** 2).sum(-1) - radius ** 2
        t_pipe = (-b + torch.sqrt(torch.clamp(b * b - a * c, min=0))) / a  # from inside: the far root
        t_end = t_axes[:, 2]
        on_pipe = t_pipe < t_end
        radial = offset + t_pipe[:, None] * rays[:, :2]
        pipe_normal = F.pad(-radial / radius, (0, 1))
        quadrant = torch.remainder(torch.floor(torch.atan2(radial[:, 1], radial[:, 0]) / (math.pi / 2)), 4).long()
        end_face = 4 + (rays[:, 2] > 0).long()
        end_normal = -torch.sign(rays[:, 2:3]) * torch.tensor([0.0, 0.0, 1.0])
        return (torch.where(on_pipe, t_pipe, t_end), torch.where(on_pipe[:, None], pipe_normal, end_normal),
                torch.where(on_pipe, quadrant, end_face))

    def intersect(self, origin: torch.Tensor, rays: torch.Tensor, objects_only: bool = False):
        """First hits of ``rays [N, 3]`` from ``origin [3]`` or ``[N, 3]``.

        Returns:
            ``(t [N], normal [N, 3], surface [N] long)``; ``t`` in units of the ray's length (inf: no object hit
            when ``objects_only``).
        """
        count = rays.shape[0]
        origin = origin.expand(count, 3)
        inf = torch.full((count,), float("inf"))
        candidates_t, candidates_n = [], []
        if not objects_only:
            t_room, normal, face = self._walls(origin, rays)
            candidates_t.append(t_room[:, None])
            candidates_n.append(normal[:, None])
        if len(self.box_half):
            local_o = ((origin[:, None] - self.box_centre).transpose(0, 1) @ self.box_rotation).transpose(0, 1)
            # One [N, 3] x [3, K*3] product for all boxes (N is large, K small).
            local_d = (rays @ self.box_rotation.transpose(0, 1).reshape(3, -1)).unflatten(-1, (-1, 3))
            safe = torch.where(local_d.abs() > 1e-12, local_d, torch.full_like(local_d, 1e-12))
            t1, t2 = (-self.box_half - local_o) / safe, (self.box_half - local_o) / safe
            t_min, t_max = torch.minimum(t1, t2), torch.maximum(t1, t2)
            t_near, axis = t_min.max(dim=-1)
            t_far = t_max.min(dim=-1).values
            hit = (t_near <= t_far) & (t_near > _EPS)
            candidates_t.append(torch.where(hit, t_near, inf[:, None]))
            local_n = -torch.sign(local_d.gather(2, axis[..., None])) * F.one_hot(axis, 3).float()
            candidates_n.append((local_n.transpose(0, 1) @ self.box_rotation.transpose(-1, -2)).transpose(0, 1))
        if len(self.sphere_radius):
            offset = origin[:, None] - self.sphere_centre
            a = (rays * rays).sum(-1)[:, None]
            b = (offset * rays[:, None]).sum(-1)
            c = (offset * offset).sum(-1) - self.sphere_radius ** 2
            disc = b * b - a * c
            t = (-b - torch.sqrt(torch.clamp(disc, min=0))) / a
            hit = (disc >= 0) & (t > _EPS)
            candidates_t.append(torch.where(hit, t, inf[:, None]))
            candidates_n.append((offset + t[..., None] * rays[:, None]) / self.sphere_radius[:, None])
        if len(self.panel_half):
            denom = rays @ self.panel_normal.T
            safe = torch.where(denom.abs() > 1e-12, denom, torch.full_like(denom, 1e-12))
            t = ((self.panel_centre[None] - origin[:, None]) * self.panel_normal).sum(-1) / safe
            rel = origin[:, None] + t[..., None] * rays[:, None] - self.panel_centre
            hit = ((rel * self.panel_u).sum(-1).abs() <= self.panel_half[:, 0]) & \
                ((rel * self.panel_v).sum(-1).abs() <= self.panel_half[:, 1]) & (t > _EPS)
            candidates_t.append(torch.where(hit, t, inf[:, None]))
            candidates_n.append(self.panel_normal.expand(count, -1, -1))
        if not candidates_t:
            return inf, torch.zeros(count, 3), torch.zeros(count, dtype=torch.long)
        all_t = torch.cat(candidates_t, 1)
        t, which = all_t.min(dim=1)
        normal = torch.cat(candidates_n, 1).gather(1, which[:, None, None].expand(-1, 1, 3))[:, 0]
        if objects_only:
            surface = which + 6
        else:
            surface = torch.where(which == 0, face, which + 5)
        return t, normal, surface

    def albedo(self, points: torch.Tensor, surface: torch.Tensor) -> torch.Tensor:
        scale = self.noise_scale[surface][:, None]
        # [-1, 1) over the n + 1 samples of the padded volume (last = first), so the pattern wraps seamlessly.
        grid = torch.remainder(points / scale, 1.0) * 2 - 1
        noise = F.grid_sample(self.noise, grid[None, :, None, None], align_corners=True,
                              padding_mode="border")[0, 0, :, 0, 0]
        period = self.period[surface][:, None]
        checker = (torch.floor(points / period).long().sum(-1) % 2).float()
        stripes = 0.5 + 0.5 * torch.sin((points * self.stripe_dir[surface]).sum(-1) * (2 * math.pi) / period[:, 0])
        pattern = self.pattern[surface]
        mix = torch.where(pattern == 0, torch.sigmoid(2.0 * noise), torch.where(pattern == 1, checker, stripes))
        mix = torch.clamp(mix + 0.15 * noise, 0.0, 1.0)[:, None]
        return self.colour_a[surface] * (1 - mix) + self.colour_b[surface] * mix

    @torch.no_grad()
    def render(self, world_from_cam: np.ndarray, K: np.ndarray, height: int, width: int):
        pose = torch.as_tensor(world_from_cam, dtype=torch.float64)
        v, u = torch.meshgrid(torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64),
                              indexing="ij")
        pixels = torch.stack([u, v, torch.ones_like(u)], -1).reshape(-1, 3)
        rays_cam = pixels @ torch.linalg.inv(torch.as_tensor(K, dtype=torch.float64)).T  # z = 1: t is z-depth
        rays = (rays_cam @ pose[:3, :3].T).float()
        origin = pose[:3, 3].float()
        depth, normal, surface = self.intersect(origin, rays)
        points = origin + depth[:, None] * rays
        normal = torch.where(((normal * rays).sum(-1) > 0)[:, None], -normal, normal)  # face the camera
        irradiance = self.params.ambient + sum(self._lamp_light(lamp, points, normal) for lamp in self.lamps)
        image = torch.clamp(self.albedo(points, surface) * irradiance[:, None], 0, 1) ** (1 / 2.2)
        return image.reshape(height, width, 3).numpy(), depth.reshape(height, width).numpy()

    def _lamp_light(self, lamp: torch.Tensor, points: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
        """``[N]`` light of one lamp on surface ``points [N, 3]`` with ``normal [N, 3]``: Lambert, falloff, shadow."""
        to_lamp = lamp - points
        distance = to_lamp.norm(dim=-1)
        direction = to_lamp / distance[:, None]
        blocker, _, _ = self.intersect(points + 2.0 * normal, direction, objects_only=True)
        lit = (blocker >= distance - 2.0).float()
        falloff = (self.light_reach / torch.clamp(distance, min=1.0)) ** 2
        power = self.params.lamp_power / math.sqrt(len(self.lamps))
        return power * torch.clamp((normal * direction).sum(-1), min=0) * torch.clamp(falloff, max=2.0) * lit


def _camera_poses(scene: _Scene, rng: np.random.Generator) -> np.ndarray:
    """Views that overlap: around one target in a room, moving forward along a corridor or a tunnel."""
    return (_room_poses if scene.params.layout == "room" else _forward_poses)(scene, rng)


def _forward_poses(scene: _Scene, rng: np.random.Generator) -> np.ndarray:
    """Views walking along the z axis, looking ahead, each ``baseline`` of the look distance ahead of the last."""
    p = scene.params
    sx, sy, sz = p.room_size
    heading = 1.0 if rng.random() < 0.5 else -1.0
    start = np.array([rng.uniform(-0.25, 0.25) * sx, rng.uniform(0.35, 0.65) * sy,
                      -heading * rng.uniform(0.2, 0.4) * sz])
    look = rng.uniform(1.0, 3.0) * max(sx, sy)  # how far ahead the camera looks
    aim = np.array([rng.normal(0, 0.1 * sx), rng.normal(0, 0.1 * sy), heading * look])
    step = aim / np.linalg.norm(aim) * p.baseline * look
    lo, hi = scene.room_lo.numpy() + 200, scene.room_hi.numpy() - 200
    poses, position = [], start
    for view in range(p.num_views):
        if view:
            candidate = position + step + rng.normal(0, 0.1 * p.baseline * look, 3)
            if np.all(candidate > lo) and np.all(candidate < hi) and not scene.inside_object(candidate):
                position = candidate
        poses.append(_look_at(position, position + aim + rng.normal(0, 0.03 * look, 3), rng.normal(0, 0.1)))
    return np.stack(poses)


def _room_poses(scene: _Scene, rng: np.random.Generator) -> np.ndarray:
    """Views that all look at one target from nearby positions, so consecutive views overlap."""
    p = scene.params
    lo, hi = scene.room_lo.numpy() + 300, scene.room_hi.numpy() - 300
    for _ in range(100):
        position = rng.uniform(lo, hi)
        if not scene.inside_object(position):
            break
    objects = [c for c in (scene.box_centre.numpy(), scene.sphere_centre.numpy()) if len(c)]
    target = np.concatenate(objects)[rng.integers(sum(len(c) for c in objects))] if objects else np.zeros(3)
    target = target + rng.normal(0, 200, 3)
    if np.linalg.norm(target - position) < 500:
        target = position + (target - position + 1e-3) / (np.linalg.norm(target - position) + 1e-3) * 500
    distance = np.linalg.norm(target - position)
    poses = [_look_at(position, target, rng.normal(0, 0.1))]
    for _ in range(1, p.num_views):
        for _ in range(100):
            candidate = poses[-1][:3, 3] + rng.normal(0, 1, 3) * p.baseline * distance / math.sqrt(3)
            if np.all(candidate > lo) and np.all(candidate < hi) and not scene.inside_object(candidate):
                break
        else:
            candidate = poses[-1][:3, 3]
        poses.append(_look_at(candidate, target + rng.normal(0, 0.05 * distance, 3), rng.normal(0, 0.1)))
    return np.stack(poses)


def render_scene(seed: int, height: int, width: int, num_views: int = 2, *, num_threads: Optional[int] = 1,
                 **overrides: Any) -> SyntheticSequence:
    """Render ``num_views`` overlapping views of the generic scene drawn from ``seed``.

    Returns:
        a ``SyntheticSequence`` (images, depth in mm, world_from_cam, K shared by the views, seed, params).
    """
    params = sample_scene_params(seed, num_views, **overrides)
    with torch_threads(num_threads):
        scene = _Scene(params)
        poses = _camera_poses(scene, np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2]))
        K = pinhole_from_fov(params.fov_deg, height, width)
        frames = [scene.render(pose, K, height, width) for pose in poses]
    params_dict: Dict[str, Any] = {**asdict(params), "height": height, "width": width}
    return SyntheticSequence(name=f"scene_{seed}", images=np.stack([f[0] for f in frames]),
                             depth=np.stack([f[1] for f in frames]), world_from_cam=poses,
                             K=np.repeat(K[None], num_views, axis=0), seed=seed, params=params_dict)


class SyntheticSceneDataset(Dataset):
    """Generic-scene snippets rendered on the fly: item i is scene ``seed + i`` (a pair by default).

    Samples follow the snippet contract (``images [V, 3, H, W]``, ``offsets`` 0..V-1, ``K``, ``depth`` mm,
    ``world_from_cam``, ``sequence``, ``frame_index``), so pretraining can stream pairs without touching disk.
    """

    def __init__(self, num_scenes: int, height: int, width: int, num_views: int = 2, seed: int = 0,
                 **overrides: Any) -> None:
        if num_scenes < 1:
            raise ValueError(f"num_scenes must be >= 1, got {num_scenes}")
        self.num_scenes, self.height, self.width, self.num_views = num_scenes, height, width, num_views
        self.seed, self.overrides = seed, overrides

    def __len__(self) -> int:
        return self.num_scenes

    def __getitem__(self, item: int) -> Dict[str, object]:
        if not 0 <= item < self.num_scenes:
            raise IndexError(f"scene index {item} out of range for {self.num_scenes} scenes")
        scene = render_scene(self.seed + item, self.height, self.width, self.num_views, **self.overrides)
        return {
            "images": torch.from_numpy(scene.images).permute(0, 3, 1, 2).contiguous(),
            "offsets": torch.arange(self.num_views),
            "K": torch.from_numpy(scene.K).float(),
            "depth": torch.from_numpy(scene.depth).float(),
            "world_from_cam": torch.from_numpy(scene.world_from_cam).float(),
            "sequence": scene.name,
            "frame_index": torch.arange(self.num_views),
        }
