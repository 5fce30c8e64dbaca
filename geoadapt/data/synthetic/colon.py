"""Procedural colonoscopy: a textured tube around a random centreline, seen by a camera carrying its own light.

The colon is the implicit surface ``f(p) = R(s, theta) - rho = 0`` (positive inside), where ``(s, rho, theta)``
are the cylindrical coordinates of ``p`` in the parallel-transport frame of the centreline: ``s`` the arc length
of the nearest centreline point, ``rho`` the distance from it and ``theta`` the angle around it. The radius map
``R`` holds the base radius, haustral folds, bumps, polyps and bubbles; the texture maps (albedo, wetness) are
also indexed by ``(s, theta)``, so every pattern is fixed to the wall and two views of a point agree.

Rays are sphere-traced against ``f`` (steps of 0.7 of the field value; fold and polyp slopes are capped so
that this cannot jump through the wall) and the crossing is then refined by regula falsi: the returned z-depth
is the geometry's to about 1e-3 mm, which is what lets the tests reproject one frame's depth onto the next. A
4x coarser pass first tells each ray where it may start, and the last grazing rays are stepped in chunks.

Shading breaks the photometric assumptions the way an endoscope does: a point light at the camera centre
(inverse-square fall-off, so brightness depends on distance), Lambertian plus sharp Blinn-Phong specular
highlights, vignetting and a per-frame auto-gain.

Units: millimetres. Axes: OpenCV camera (x right, y down, z forward); ``world_from_cam`` camera-to-world.

Example:
    >>> seq = render_colon_sequence(seed=3, num_frames=4, height=128, width=128)
    >>> seq.images.shape, seq.depth.shape, seq.world_from_cam.shape, seq.K.shape
    ((4, 128, 128, 3), (4, 128, 128), (4, 4, 4), (4, 3, 3))
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ...checks import check_in_range
from .noise import band_noise_2d, torch_threads

__all__ = ["ColonParams", "ColonScene", "SyntheticSequence", "pinhole_from_fov", "render_colon_sequence",
           "sample_colon_params"]

_STREAMS = ("params", "centreline", "features", "texture", "camera")
_RAYS_PER_BATCH = 65536


def _streams(seed: int) -> Dict[str, np.random.Generator]:
    """Independent generators per aspect, so adding a parameter to one aspect does not reshuffle the others."""
    children = np.random.SeedSequence(seed).spawn(len(_STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(_STREAMS, children)}


class _Sinusoids:
    """A smooth random function of one variable: a sum of sinusoids with unit standard deviation."""

    def __init__(self, rng: np.random.Generator, min_period: float, max_period: float, count: int = 6) -> None:
        self.frequency = 2 * np.pi / np.exp(rng.uniform(np.log(min_period), np.log(max_period), count))
        self.phase = rng.uniform(0, 2 * np.pi, count)
        self.amplitude = np.sqrt(2.0 / count)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)[..., None]
        return self.amplitude * np.sin(x * self.frequency + self.phase).sum(-1)


@dataclass
class ColonParams:
    """Every setting of one synthetic colonoscopy sequence (lengths in mm, angles in degrees).

    ``sample_colon_params(seed)`` draws them all from the seed; the random layout (centreline, folds, polyps,
    textures, camera path) is drawn from the same seed, so ``(seed, params)`` reproduces a sequence exactly.
    """

    seed: int
    num_frames: int
    # tube
    radius_mean: float = 18.0
    radius_variation: float = 0.15
    curvature_std: float = 0.008
    max_heading_deg: float = 60.0
    fold_spacing: float = 25.0
    fold_depth: float = 0.22
    fold_width: float = 3.0
    bump_amplitude: float = 0.15
    num_polyps: int = 2
    polyp_height: float = 5.0
    polyp_width: float = 4.0
    bubbles_per_metre: float = 40.0
    # texture
    base_color: tuple = (0.75, 0.22, 0.14)
    vessel_contrast: float = 0.35
    textureless_fraction: float = 0.45
    # light and sensor
    light_distance: float = 30.0
    specular: float = 0.5
    shininess: float = 80.0
    vignetting: float = 0.4
    gain_jitter: float = 0.1
    # camera
    fov_deg: float = 90.0
    speed: float = 1.2
    speed_variation: float = 0.5
    lateral_offset: float = 0.25
    look_jitter_deg: float = 8.0
    roll_std_deg: float = 25.0

    def __post_init__(self) -> None:
        check_in_range(self.num_frames, "num_frames", 1)
        check_in_range(self.fov_deg, "fov_deg (a pinhole camera)", 10.0, 160.0)
        check_in_range(self.lateral_offset, "lateral_offset (a fraction of the radius)", 0.0, 0.5, high_inclusive=False)
        if self.speed <= 0:
            raise ValueError(f"speed (mm per frame) must be positive, got {self.speed}")
        self.base_color = tuple(float(c) for c in self.base_color)

    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)


def sample_colon_params(seed: int, num_frames: int, **overrides: Any) -> ColonParams:
    """Draw every setting of a sequence from ``seed``; keyword ``overrides`` replace drawn values."""
    rng = _streams(seed)["params"]
    drawn = dict(
        radius_mean=rng.uniform(13.0, 22.0),
        radius_variation=rng.uniform(0.05, 0.2),
        curvature_std=rng.uniform(0.003, 0.01),
        fold_spacing=rng.uniform(18.0, 35.0),
        fold_depth=rng.uniform(0.1, 0.3),
        fold_width=rng.uniform(2.5, 4.5),
        bump_amplitude=rng.uniform(0.05, 0.25),
        num_polyps=int(rng.integers(0, 4)),
        polyp_height=rng.uniform(3.0, 7.0),
        polyp_width=rng.uniform(3.0, 6.0),
        bubbles_per_metre=rng.uniform(0.0, 80.0),
        base_color=tuple(np.clip(np.array([0.75, 0.22, 0.14]) * rng.uniform(0.85, 1.15, 3), 0.02, 0.95)),
        vessel_contrast=rng.uniform(0.3, 0.7),
        textureless_fraction=rng.uniform(0.3, 0.65),
        light_distance=rng.uniform(22.0, 40.0),
        specular=rng.uniform(0.3, 0.8),
        shininess=rng.uniform(40.0, 200.0),
        vignetting=rng.uniform(0.2, 0.6),
        gain_jitter=rng.uniform(0.0, 0.15),
        fov_deg=rng.uniform(60.0, 120.0),
        speed=rng.uniform(0.6, 2.0),
        speed_variation=rng.uniform(0.2, 0.7),
        lateral_offset=rng.uniform(0.0, 0.3),
        look_jitter_deg=rng.uniform(0.0, 12.0),
        roll_std_deg=rng.uniform(0.0, 40.0),
    )
    unknown = set(overrides) - {f.name for f in dataclasses.fields(ColonParams)}
    if unknown:
        raise TypeError(f"unknown colon parameter(s) {sorted(unknown)}; valid: "
                        f"{[f.name for f in dataclasses.fields(ColonParams)]}")
    drawn.update(overrides)
    return ColonParams(seed=seed, num_frames=num_frames, **drawn)


@dataclass
class SyntheticSequence:
    """Frames rendered with exact ground truth.

    Attributes:
        name: sequence name.
        images: ``[N, H, W, 3]`` float32 RGB in [0, 1].
        depth: ``[N, H, W]`` float32 z-depth in mm, 0 where no surface was found.
        world_from_cam: ``[N, 4, 4]`` float64 camera-to-world, OpenCV axes, mm.
        K: ``[N, 3, 3]`` float64 pinhole intrinsics in pixels (integer pixel grid).
        seed: the seed that reproduces the sequence.
        params: every setting (JSON-serialisable).
    """

    name: str
    images: np.ndarray
    depth: np.ndarray
    world_from_cam: np.ndarray
    K: np.ndarray
    seed: int
    params: Dict[str, Any] = field(default_factory=dict)


def pinhole_from_fov(fov_deg: float, height: int, width: int) -> np.ndarray:
    """``[3, 3]`` K with horizontal field of view ``fov_deg``, square pixels, principal point (W/2, H/2)."""
    focal = (width / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    return np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])


def _rotate(vectors: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation of ``vectors [k, 3]`` about the unit ``axis``."""
    cos, sin = math.cos(angle), math.sin(angle)
    return vectors * cos + np.cross(axis, vectors) * sin + np.outer(vectors @ axis, axis) * (1 - cos)


class ColonScene:
    """The geometry, textures and camera path of one sequence, built from its parameters.

    Args:
        params: the sequence's settings (``sample_colon_params``).
        device: torch device for rendering.
    """

    _DS = 1.0          # centreline sample spacing (mm)
    _MAP_DS = 0.35     # radius-map row spacing (mm)
    _MAP_COLS = 360
    _TEX_DS = 0.25     # texture row spacing (mm)
    _TEX_COLS = 512
    _BEHIND = 60.0     # tube length behind the first camera position (mm)
    _AHEAD = 260.0     # ... and ahead of the last one
    _REFINEMENTS = 3
    _TAIL_CHUNK = 16
    _COARSE = 4        # coarse pass at 1/4 resolution finds where full-resolution rays can start

    def __init__(self, params: ColonParams, device: Optional[torch.device] = None) -> None:
        self.params = params
        self.device = torch.device(device or "cpu")
        rngs = _streams(params.seed)
        self._camera_rng = rngs["camera"]
        self._camera_functions = {name: _Sinusoids(self._camera_rng, 8.0, 60.0)
                                  for name in ("speed", "offset_x", "offset_y", "yaw", "pitch", "roll", "gain")}
        travel = self._travel(np.arange(params.num_frames))
        self.length = float(self._BEHIND + travel[-1] + self._AHEAD)
        self._radius_function = _Sinusoids(rngs["centreline"], 40.0, 200.0)
        self._build_centreline(rngs["centreline"])
        self._build_radius_map(rngs["features"])
        self._build_textures(rngs["texture"])

    # ---------------------------------------------------------------- geometry
    def _build_centreline(self, rng: np.random.Generator) -> None:
        """Integrate a parallel-transport (Bishop) frame along a random curvature, kept within a cone of +z."""
        p = self.params
        count = int(math.ceil(self.length / self._DS)) + 2
        kappa1, kappa2 = _Sinusoids(rng, 40.0, 160.0), _Sinusoids(rng, 40.0, 160.0)
        s = np.arange(count) * self._DS
        k1, k2 = p.curvature_std * kappa1(s), p.curvature_std * kappa2(s)
        # Keep rho * curvature < 0.6 inside the tube, so the nearest centreline point is unique.
        limit = 0.6 / (p.radius_mean * (1 + 2 * p.radius_variation) * 1.2)
        frames = np.zeros((count, 4, 3))
        frame = np.eye(3)[[2, 0, 1]]  # tangent +z, normals +x, +y
        position = np.zeros(3)
        max_heading = math.radians(p.max_heading_deg)
        for i in range(count):
            frames[i, 0], frames[i, 1:] = position, frame
            tangent, n1, n2 = frame
            bend = k1[i] * n1 + k2[i] * n2
            heading = math.acos(np.clip(tangent[2], -1.0, 1.0))
            if heading > 0.5 * max_heading:  # steer back towards +z, harder near the cone's edge
                back = np.array([0.0, 0.0, 1.0]) - tangent[2] * tangent
                bend = bend + limit * (heading / max_heading) * back / (np.linalg.norm(back) + 1e-12)
            magnitude = np.linalg.norm(bend)
            if magnitude > limit:
                bend *= limit / magnitude
                magnitude = limit
            position = position + tangent * self._DS
            if magnitude > 1e-12:
                axis = np.cross(tangent, bend / magnitude)
                frame = _rotate(frame, axis / np.linalg.norm(axis), magnitude * self._DS)
        self._frames_np = frames
        # [M, 12]: centre, tangent, normal 1, normal 2 per sample, linearly interpolated by _frame_at.
        table = frames.reshape(count, 12)
        # Row i holds samples i and i + 1, so one gather serves the interpolation.
        self._table = torch.from_numpy(np.concatenate([table, np.roll(table, -1, axis=0)], axis=1)).float().to(self.device)

    def base_radius(self, s: np.ndarray) -> np.ndarray:
        p = self.params
        return p.radius_mean * (1 + p.radius_variation * self._radius_function(s))

    def _build_radius_map(self, rng: np.random.Generator) -> None:
        p = self.params
        rows = int(math.ceil(self.length / self._MAP_DS)) + 1
        cols = self._MAP_COLS
        s = torch.arange(rows, dtype=torch.float64)[:, None] * self._MAP_DS
        theta = torch.arange(cols, dtype=torch.float64)[None, :] * (2 * math.pi / cols) - math.pi
        r0 = torch.from_numpy(self.base_radius(s[:, 0].numpy()))[:, None]
        radius = r0.expand(rows, cols).clone()
        # Haustral folds: ridges across the tube, deepest on three lobes between the taeniae.
        fold_s = self._BEHIND * 0.5
        while fold_s < self.length:
            fold_s += p.fold_spacing * rng.uniform(0.7, 1.3)
            width = p.fold_width * rng.uniform(0.8, 1.2)
            depth = p.fold_depth * rng.uniform(0.6, 1.2) * float(self.base_radius(np.array(fold_s)))
            depth = min(depth, width)  # slope below ~0.6 keeps the sphere tracing exact
            phase, floor = rng.uniform(0, 2 * math.pi), rng.uniform(0.0, 0.5)
            lo, hi = max(0, int((fold_s - 4 * width) / self._MAP_DS)), min(rows, int((fold_s + 4 * width) / self._MAP_DS) + 1)
            if lo >= hi:
                continue
            profile = torch.exp(-0.5 * ((s[lo:hi] - fold_s) / width) ** 2)
            lobes = floor + (1 - floor) * 0.5 * (1 + torch.cos(3 * (theta - phase)))
            radius[lo:hi] -= depth * profile * lobes
        # Small bumps everywhere (cells are about isotropic: MAP_DS along s, 2 pi r / cols around).
        bumps = band_noise_2d(torch.Generator().manual_seed(int(rng.integers(2 ** 31))), rows, cols,
                              (5.0 / self._MAP_DS,))[0].double()
        radius += p.bump_amplitude * bumps
        # Polyps (smooth mounds) and bubbles (small caps).
        r0_mean = p.radius_mean
        features = [(rng.uniform(self._BEHIND, self.length - 20), rng.uniform(-math.pi, math.pi),
                     p.polyp_height * rng.uniform(0.6, 1.2), p.polyp_width * rng.uniform(0.7, 1.3), "polyp")
                    for _ in range(p.num_polyps)]
        num_bubbles = rng.poisson(p.bubbles_per_metre * self.length / 1000.0)
        features += [(rng.uniform(0, self.length), rng.uniform(-math.pi, math.pi), 0.0, rng.uniform(0.4, 1.2),
                      "bubble") for _ in range(num_bubbles)]
        for centre_s, centre_theta, height, width, kind in features:
            reach = 3 * width if kind == "polyp" else width
            lo, hi = max(0, int((centre_s - reach) / self._MAP_DS)), min(rows, int((centre_s + reach) / self._MAP_DS) + 2)
            if lo >= hi:
                continue
            dtheta = torch.remainder(theta - centre_theta + math.pi, 2 * math.pi) - math.pi
            dist2 = (s[lo:hi] - centre_s) ** 2 + (r0_mean * dtheta) ** 2
            if kind == "polyp":
                radius[lo:hi] -= min(height, width, 0.3 * float(self.base_radius(np.array(centre_s)))) * \
                    torch.exp(-0.5 * dist2 / width ** 2)
            else:
                radius[lo:hi] -= 0.6 * width * torch.sqrt(torch.clamp(1 - dist2 / width ** 2, min=0.0))
        radius = torch.clamp(radius, min=0.3 * p.radius_mean)
        wrapped = torch.cat([radius, radius[:, :1]], dim=1)  # column `cols` is theta = +pi = column 0
        self._radius_map = wrapped.float()[None, None].to(self.device)
        slope_s = torch.gradient(wrapped, spacing=self._MAP_DS, dim=0)[0]
        around = torch.cat([radius[:, -1:], radius, radius[:, :2]], dim=1)
        slope_theta = (around[:, 2:] - around[:, :-2]) / (2 * 2 * math.pi / cols)
        self._radius_slopes = torch.stack([slope_s, slope_theta]).float()[None].to(self.device)
        self._map_rows = rows

    def _build_textures(self, rng: np.random.Generator) -> None:
        """Albedo and wetness maps: mottled mucosa, vessels, large near-textureless areas, bright specks."""
        p = self.params
        rows = int(math.ceil(self.length / self._TEX_DS)) + 1
        cols = self._TEX_COLS
        scale = 1.0 / self._TEX_DS  # samples per mm (cells about isotropic at the mean radius)
        gen = torch.Generator().manual_seed(int(rng.integers(2 ** 31)))
        low, region, mid, fine, vessel_big, vessel_small, wet, speck = band_noise_2d(
            gen, rows, cols, (40 * scale, 30 * scale, 6 * scale, 1.5 * scale, 8 * scale, 3 * scale, 10 * scale,
                              0.6 * scale))
        threshold = float(torch.quantile(region[::8, ::8].flatten(), p.textureless_fraction))
        detail = torch.sigmoid(3.0 * (region - threshold))  # ~0 in the textureless areas
        # Thin ridges of band noise branch like vessels; a low-frequency mask keeps them to patches.
        vessel_patches = torch.sigmoid(4.0 * (low + 0.3))
        vessels = torch.clamp(1 - vessel_big.abs() / 0.08, min=0) ** 2 + \
            0.5 * torch.clamp(1 - vessel_small.abs() / 0.06, min=0) ** 2
        vessels = torch.clamp(vessels * vessel_patches * detail, max=1.0)
        base = torch.tensor(p.base_color)[:, None, None]  # linear (pre-gamma) reflectance
        vessel_tint = torch.tensor([0.35, 1.0, 0.9])[:, None, None]  # vessels absorb green and blue most
        albedo = base * (1 + 0.12 * low) * (1 + detail * (0.1 * mid + 0.06 * fine))
        albedo = albedo * (1 - p.vessel_contrast * vessels * vessel_tint)
        wetness = torch.clamp(0.7 + 0.25 * wet, 0.0, 1.0) + 3.0 * (speck > 3.2).float()
        maps = torch.cat([torch.clamp(albedo, 0.0, 1.0), wetness[None]], dim=0)
        maps = torch.cat([maps, maps[:, :, :1]], dim=2)
        self._texture_map = maps[None].float().to(self.device)
        self._tex_rows = rows

    def _frame_at(self, s: torch.Tensor):
        """Centre, tangent and normals at arc length ``s [N]`` (linear interpolation of the samples)."""
        position = torch.clamp(s / self._DS, 0.0, self._table.shape[0] - 1.001)
        index = position.floor().long()
        weight = (position - index)[:, None]
        pair = self._table.index_select(0, index)
        rows = torch.lerp(pair[:, :12], pair[:, 12:], weight)
        return rows[:, 0:3], rows[:, 3:6], rows[:, 6:9], rows[:, 9:12]

    def _sample_map(self, mapping: torch.Tensor, map_rows: int, row_ds: float, s: torch.Tensor,
                    theta: torch.Tensor) -> torch.Tensor:
        grid = torch.stack([theta / math.pi, 2 * (s / row_ds) / (map_rows - 1) - 1], dim=-1)
        return F.grid_sample(mapping, grid[None, :, None, :], mode="bilinear", padding_mode="border",
                             align_corners=True)[0, :, :, 0]

    def locate(self, points: torch.Tensor, s: torch.Tensor, iterations: int = 1):
        """Cylindrical coordinates of ``points [N, 3]`` around the centreline, from the guess ``s [N]``.

        Each iteration moves ``s`` to the foot of the perpendicular on the local tangent (Newton's step for the
        nearest centreline point); warm starts from the previous marching step need one.

        Returns:
            ``(s, rho, theta, tangent, e_rho, e_theta)``: ``s [N]`` may leave the tube's range (the end caps use
            that); the unit vectors ``[N, 3]`` are the local frame used for shading.
        """
        centre, tangent, n1, n2 = self._frame_at(s)
        for _ in range(iterations):
            s = torch.clamp(s, 0.0, self.length) + ((points - centre) * tangent).sum(-1)
            centre, tangent, n1, n2 = self._frame_at(s)
        offset = points - centre
        x, y = (offset * n1).sum(-1), (offset * n2).sum(-1)
        return s, torch.hypot(x, y), torch.atan2(y, x), (tangent, n1, n2, x, y)

    def field(self, points: torch.Tensor, s: torch.Tensor, iterations: int = 1):
        """Signed field (mm, positive inside the lumen) at ``points [N, 3]``; returns ``(f [N], s [N], theta [N])``."""
        s, rho, theta, _ = self.locate(points, s, iterations)
        radius = self._sample_map(self._radius_map, self._map_rows, self._MAP_DS, s, theta)[0]
        f = torch.minimum(radius - rho, torch.minimum(s - 1.0, (self.length - 1.0) - s))  # closed ends
        return f, s, theta

    def _normals(self, points: torch.Tensor, s: torch.Tensor):
        """Unit normals pointing into the lumen (the field's gradient from the radius map's derivatives).

        Returns:
            ``(normals [N, 3], s [N], theta [N])`` with ``s`` and ``theta`` refined for texture look-ups.
        """
        s, rho, theta, (tangent, n1, n2, x, y) = self.locate(points, s, iterations=3)
        derivatives = self._sample_map(self._radius_slopes, self._map_rows, self._MAP_DS, s, theta)
        rho = torch.clamp(rho, min=1e-6)
        e_rho = (x[:, None] * n1 + y[:, None] * n2) / rho[:, None]
        e_theta = (x[:, None] * n2 - y[:, None] * n1) / rho[:, None]
        gradient = derivatives[0][:, None] * tangent + (derivatives[1] / rho)[:, None] * e_theta - e_rho
        return gradient / torch.clamp(gradient.norm(dim=-1, keepdim=True), min=1e-9), s, theta

    # ---------------------------------------------------------------- camera
    def _travel(self, frames: np.ndarray) -> np.ndarray:
        """Arc length travelled by frame index (mm), with smoothly varying speed."""
        p = self.params
        speed = p.speed * np.clip(1 + p.speed_variation * self._camera_functions["speed"](frames), 0.1, None)
        return np.concatenate([[0.0], np.cumsum(speed[:-1])])

    def camera_poses(self) -> np.ndarray:
        """``[N, 4, 4]`` camera-to-world of every frame (OpenCV axes): along the lumen with offset and jitter."""
        p = self.params
        frames = np.arange(p.num_frames, dtype=np.float64)
        fn = self._camera_functions
        s_cam = self._BEHIND + self._travel(frames)
        poses = np.zeros((p.num_frames, 4, 4))
        for i, s in enumerate(s_cam):
            centre, tangent, n1, n2 = self._frames_np_at(s)
            radius = float(self.base_radius(np.array(s)))
            offset = p.lateral_offset * radius * np.array([fn["offset_x"](i), fn["offset_y"](i)]) / math.sqrt(2)
            position = centre + offset[0] * n1 + offset[1] * n2
            position = self._keep_inside(position, s, centre)
            ahead, _, _, _ = self._frames_np_at(s + 20.0)
            forward = ahead - position
            forward /= np.linalg.norm(forward)
            yaw, pitch = (math.radians(p.look_jitter_deg) * fn[k](i) for k in ("yaw", "pitch"))
            right = np.cross(forward, n2)
            right /= np.linalg.norm(right)
            forward = _rotate(forward[None], np.cross(forward, right), yaw)[0]
            forward = _rotate(forward[None], right, pitch)[0]
            right = np.cross(forward, n2)
            right /= np.linalg.norm(right)
            right = _rotate(right[None], forward, math.radians(p.roll_std_deg) * fn["roll"](i))[0]
            down = np.cross(forward, right)
            poses[i, :3, :3] = np.stack([right, down, forward], axis=1)
            poses[i, :3, 3] = position
            poses[i, 3, 3] = 1.0
        return poses

    def _frames_np_at(self, s: float):
        position = min(max(s / self._DS, 0.0), len(self._frames_np) - 1.001)
        index = int(position)
        rows = self._frames_np[index] * (1 - (position - index)) + self._frames_np[index + 1] * (position - index)
        return rows[0], rows[1], rows[2], rows[3]

    def _keep_inside(self, position: np.ndarray, s: float, centre: np.ndarray, margin: float = 3.0) -> np.ndarray:
        """Pull a camera position towards the centreline until it is ``margin`` mm away from the wall."""
        for _ in range(20):
            points = torch.tensor(position[None], dtype=torch.float32, device=self.device)
            f, _, _ = self.field(points, torch.tensor([s], dtype=torch.float32, device=self.device), iterations=4)
            if float(f[0]) >= margin:
                break
            position = centre + 0.7 * (position - centre)
        return position

    def frame_gain(self, index: int) -> float:
        return float(1 + self.params.gain_jitter * self._camera_functions["gain"](index))

    # ---------------------------------------------------------------- rendering
    def render(self, world_from_cam: np.ndarray, K: np.ndarray, height: int, width: int,
               gain: float = 1.0, max_steps: int = 120):
        """Render one frame: ``(image [H, W, 3] float32 in [0, 1], depth [H, W] float32 mm, 0 = no hit)``."""
        images, depth = self.render_batch(np.asarray(world_from_cam)[None], K, height, width, [gain], max_steps)
        return images[0], depth[0]

    @torch.no_grad()
    def render_batch(self, world_from_cam: np.ndarray, K: np.ndarray, height: int, width: int,
                     gains: Optional[Sequence[float]] = None, max_steps: int = 120):
        """Render several frames in one march (their rays share every tensor operation, which is what costs).

        Args:
            world_from_cam: ``[B, 4, 4]`` camera-to-world (mm).
            K: ``[3, 3]`` pinhole intrinsics shared by the frames.
            height, width: image size.
            gains: ``B`` sensor gains (auto-exposure), default 1.

        Returns:
            ``(images [B, H, W, 3] float32 in [0, 1], depth [B, H, W] float32 mm, 0 where no hit)``, numpy.
        """
        device = self.device
        poses = torch.as_tensor(np.asarray(world_from_cam), dtype=torch.float64)
        batch, count = poses.shape[0], height * width
        gains = torch.ones(batch) if gains is None else torch.as_tensor(list(gains), dtype=torch.float32)
        rays, origins = self._camera_rays(poses, K, height, width, 1, 0.0)
        s_camera = torch.tensor([self._camera_s(pose[:3, 3].numpy()) for pose in poses], dtype=torch.float32)
        t_start, s_start = self._coarse_start(poses, K, height, width, s_camera, max_steps)
        depth, s_hit = self._march(origins, rays, t_start, s_start, max_steps)

        hit = depth > 0
        points = origins + depth[:, None] * rays
        normals, s_final, theta = self._normals(points, s_hit)
        maps = self._sample_map(self._texture_map, self._tex_rows, self._TEX_DS, s_final, theta)
        albedo, wetness = maps[:3].T, maps[3]
        to_light = origins - points
        distance = torch.clamp(to_light.norm(dim=-1), min=1e-3)
        light_dir = to_light / distance[:, None]
        p = self.params
        lambert = torch.clamp((normals * light_dir).sum(-1), min=0.0)
        # The light sits at the camera, so the half vector is the direction to the camera.
        specular = p.specular * wetness * lambert ** p.shininess
        irradiance = (p.light_distance / distance) ** 2
        radiance = irradiance[:, None] * (albedo * lambert[:, None] + specular[:, None])
        v, u = torch.meshgrid(torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32),
                              indexing="ij")
        r2 = ((u - width / 2) ** 2 + (v - height / 2) ** 2) / ((width / 2) ** 2 + (height / 2) ** 2)
        vignette = (1 - p.vignetting * r2).reshape(-1).repeat(batch).to(device)
        gain = gains.repeat_interleave(count).to(device)
        image = torch.clamp((gain * vignette)[:, None] * radiance, 0.0, 1.0) ** (1 / 2.2)
        image = torch.where(hit[:, None], image, torch.zeros_like(image))
        return (image.reshape(batch, height, width, 3).cpu().numpy(),
                torch.where(hit, depth, torch.zeros_like(depth)).reshape(batch, height, width).cpu().numpy())

    def _camera_rays(self, poses: torch.Tensor, K: np.ndarray, height: int, width: int, stride: int,
                     offset: float):
        """World rays (z = 1 in the camera, so the ray parameter is z-depth) and origins, ``[B*h*w, 3]`` each,
        of the pixels ``offset + stride * i`` of ``B`` cameras."""
        rows, cols = -(-height // stride), -(-width // stride)
        v, u = torch.meshgrid(torch.arange(rows, dtype=torch.float64) * stride + offset,
                              torch.arange(cols, dtype=torch.float64) * stride + offset, indexing="ij")
        pixels = torch.stack([u, v, torch.ones_like(u)], dim=-1).reshape(-1, 3)
        rays_cam = pixels @ torch.linalg.inv(torch.as_tensor(K, dtype=torch.float64)).T
        rays = (rays_cam @ poses[:, :3, :3].transpose(-1, -2)).reshape(-1, 3).float().to(self.device)
        origins = poses[:, None, :3, 3].expand(-1, rows * cols, 3).reshape(-1, 3).float().to(self.device)
        return rays, origins

    def _camera_s(self, position: np.ndarray) -> float:
        distances = np.linalg.norm(self._frames_np[:, 0] - position, axis=1)
        return float(np.argmin(distances) * self._DS)

    def _coarse_start(self, poses: torch.Tensor, K: np.ndarray, height: int, width: int, s_camera: torch.Tensor,
                      max_steps: int):
        """Where each full-resolution ray may safely start: a fraction of the nearest depth seen by the rays of a
        4x coarser image around it (3 x 3 coarse neighbours), so most rays skip the empty lumen.

        Returns:
            ``(t_start [B*H*W], s_start [B*H*W])``; rays without a safe start begin at the camera.
        """
        batch, count = poses.shape[0], height * width
        device = self.device
        factor = self._COARSE
        if height < 4 * factor or width < 4 * factor:
            return torch.zeros(batch * count, device=device), s_camera.repeat_interleave(count).to(device)
        coarse_h, coarse_w = -(-height // factor), -(-width // factor)
        rays, origins = self._camera_rays(poses, K, height, width, factor, (factor - 1) / 2)
        start = torch.zeros(rays.shape[0], device=device)
        depth, s_hit = self._march(origins, rays, start, s_camera.repeat_interleave(coarse_h * coarse_w).to(device),
                                   max_steps)
        # Invalid coarse rays (depth 0) give 0 through the min: their neighbours start at the camera.
        nearest = -F.max_pool2d(-depth.view(batch, 1, coarse_h, coarse_w), 3, stride=1, padding=1)
        t_start = (0.95 * nearest).repeat_interleave(factor, 2).repeat_interleave(factor, 3)[:, 0, :height, :width]
        s_start = s_hit.view(batch, 1, coarse_h, coarse_w).repeat_interleave(factor, 2).repeat_interleave(factor, 3)
        return t_start.reshape(-1), s_start[:, 0, :height, :width].reshape(-1)

    def _march(self, origins: torch.Tensor, rays: torch.Tensor, t_start: torch.Tensor, s_start: torch.Tensor,
               max_steps: int):
        """Sphere-trace ``rays [N, 3]`` (z-component 1 in the camera) from ``origins [N, 3]``, then refine the
        crossing.

        Args:
            t_start: ``[N]`` where each ray starts (inside the lumen; rays whose start is not are restarted at 0).
            s_start: ``[N]`` arc-length guesses near the start points.

        Returns:
            ``(t [N], s [N])``: z-depth of the first crossing (0 for rays that found none) and its arc length.
        """
        count = rays.shape[0]
        device = rays.device
        # Bracket [lo, hi] of every ray's first sign change with the field values there, refined together.
        lo, hi = torch.zeros(count, device=device), torch.zeros(count, device=device)
        f_lo, f_hi = torch.zeros(count, device=device), torch.zeros(count, device=device)
        s_hit = s_start.clone()
        found = torch.zeros(count, dtype=torch.bool, device=device)
        active = torch.arange(count, device=device)
        o, d, inv = origins, rays, 1.0 / rays.norm(dim=-1)
        s = s_hit.clone()
        tail = max(256, count // 16)
        chunk = torch.arange(1, self._TAIL_CHUNK + 1, device=device, dtype=torch.float32)
        t_prev = t_start.clone()
        f_prev, s, _ = self.field(o + t_prev[:, None] * d, s)
        outside = f_prev <= 0
        if bool(outside.any()):  # the camera itself is inside (camera_poses keeps a margin to the wall)
            t_prev[outside] = 0.0
            f_prev[outside], s[outside], _ = self.field(o[outside], s[outside], 3)
        t = t_prev + 0.7 * f_prev * inv
        for _ in range(max_steps):
            if active.numel() > tail:
                f, s, _ = self.field(o + t[:, None] * d, s)
                t_next, samples_f, samples_s = t[:, None], f[:, None], s[:, None]
                t_from, f_from = t_prev[:, None], f_prev[:, None]
            else:
                # The last few (grazing) rays: evaluate a chunk of steps at once rather than one per loop,
                # with steps short enough (<= 2 mm) not to jump through a fold's rim.
                step = torch.maximum(torch.clamp(0.7 * f_prev, max=2.0), 0.05 + 0.01 * t_prev / inv)
                t_next = t_prev[:, None] + chunk * (step * inv)[:, None]
                points = (o[:, None] + t_next[..., None] * d[:, None]).reshape(-1, 3)
                samples_f, samples_s, _ = self.field(points, s.repeat_interleave(len(chunk)), iterations=2)
                samples_f, samples_s = samples_f.view(-1, len(chunk)), samples_s.view(-1, len(chunk))
                t_from = torch.cat([t_prev[:, None], t_next[:, :-1]], 1)
                f_from = torch.cat([f_prev[:, None], samples_f[:, :-1]], 1)
            negative = samples_f < 0
            crossed = negative.any(1)
            if bool(crossed.any()):
                first = torch.argmax(negative.int(), dim=1)[crossed][:, None]
                done = active[crossed]
                lo[done] = t_from[crossed].gather(1, first)[:, 0]
                hi[done] = t_next[crossed].gather(1, first)[:, 0]
                f_lo[done] = f_from[crossed].gather(1, first)[:, 0]
                f_hi[done] = samples_f[crossed].gather(1, first)[:, 0]
                s_hit[done] = samples_s[crossed].gather(1, first)[:, 0]
                found[done] = True
                keep = ~crossed
                active, o, d, inv = active[keep], o[keep], d[keep], inv[keep]
                t_next, samples_f, samples_s = t_next[keep], samples_f[keep], samples_s[keep]
                if active.numel() == 0:
                    break
            t_prev, f_prev, s = t_next[:, -1], samples_f[:, -1], samples_s[:, -1]
            # 0.7 of the field value is a safe step for slopes up to ~0.4 (folds and polyps are capped near that);
            # the floor, growing with distance, keeps grazing rays from stalling.
            t = t_prev + torch.maximum(0.7 * f_prev, 0.05 + 0.01 * t_prev / inv) * inv
        index = found.nonzero().squeeze(1)
        depth = torch.zeros(count, device=device)
        depth[index], s_hit[index] = self._refine_crossing(origins[index], rays[index], lo[index], hi[index],
                                                           f_lo[index], f_hi[index], s_hit[index])
        return depth, s_hit

    def _refine_crossing(self, origins: torch.Tensor, rays: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor,
                         f_lo: torch.Tensor, f_hi: torch.Tensor, s: torch.Tensor):
        """The crossing inside each ray's bracket ``[lo, hi]`` (field values ``f_lo >= 0 > f_hi``): ``(t, s)``.

        The field is nearly linear across the small bracket: Illinois-type regula falsi converges in a few steps.
        """
        for _ in range(self._REFINEMENTS):
            mid = hi - f_hi * (hi - lo) / torch.clamp(f_hi - f_lo, max=-1e-12)
            mid = torch.minimum(torch.maximum(mid, lo), hi)
            f_mid, s, _ = self.field(origins + mid[:, None] * rays, s)
            inside = f_mid >= 0
            lo, f_lo = torch.where(inside, mid, lo), torch.where(inside, f_mid, 0.5 * f_lo)
            hi, f_hi = torch.where(inside, hi, mid), torch.where(inside, 0.5 * f_hi, f_mid)
        return hi - f_hi * (hi - lo) / torch.clamp(f_hi - f_lo, max=-1e-12), s


def render_colon_sequence(seed: int, num_frames: int, height: int, width: int, *, name: Optional[str] = None,
                          device: Optional[torch.device] = None, progress: bool = False,
                          num_threads: Optional[int] = 1, **overrides: Any) -> SyntheticSequence:
    """Render a whole synthetic colonoscopy sequence from its seed.

    Args:
        seed: draws every parameter and the random layout.
        num_frames: frames along the camera path.
        height, width: image size; K scales with it (horizontal field of view ``fov_deg``).
        name: the sequence's name (default ``colon_<seed>``).
        progress: show a tqdm bar over frames.
        num_threads: torch threads while rendering (None: the current setting). One is fastest on a busy CPU.
        **overrides: fixed values for any ``ColonParams`` field.

    Returns:
        a ``SyntheticSequence`` (images, depth mm, world_from_cam, K, seed, params).
    """
    params = sample_colon_params(seed, num_frames, **overrides)
    with torch_threads(num_threads):
        return _render(params, height, width, name, device, progress)


def _render(params: ColonParams, height: int, width: int, name: Optional[str], device: Optional[torch.device],
            progress: bool) -> SyntheticSequence:
    seed, num_frames = params.seed, params.num_frames
    scene = ColonScene(params, device=device)
    poses = scene.camera_poses()
    K = pinhole_from_fov(params.fov_deg, height, width)
    images = np.zeros((num_frames, height, width, 3), dtype=np.float32)
    depth = np.zeros((num_frames, height, width), dtype=np.float32)
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=num_frames, desc=f"colon seed {seed}", unit="frame", leave=False)
    # Frames are marched in batches: the tensors stay small enough to be cheap, and the per-operation overhead
    # that dominates one small image is shared.
    batch = max(1, _RAYS_PER_BATCH // (height * width))
    for start in range(0, num_frames, batch):
        chunk = list(range(start, min(start + batch, num_frames)))
        images[chunk], depth[chunk] = scene.render_batch(poses[chunk], K, height, width,
                                                         [scene.frame_gain(i) for i in chunk])
        if progress:
            bar.update(len(chunk))
    if progress:
        bar.close()
    return SyntheticSequence(name=name or f"colon_{seed}", images=images, depth=depth, world_from_cam=poses,
                             K=np.repeat(K[None], num_frames, axis=0), seed=seed,
                             params={**params.to_dict(), "height": height, "width": width})
