"""Non-pinhole endoscope cameras: Scaramuzza's omnidirectional model (C3VD) and Kannala-Brandt (EndoMapper).

Each model gives rays for pixels (``unproject``), pixels for points (``project``) and an undistortion to a
pinhole camera (``undistorter``), which the loaders apply to images and depth (z-depth is the same in both
models: same centre, same optical axis). Pixel grid: integer index, (u, v) = (column, row).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Tuple

import cv2
import numpy as np

__all__ = ["OmnidirectionalCamera", "KannalaBrandtCamera", "C3VD_CAMERA", "pinhole_matrix"]

Remap = Callable[[np.ndarray, Optional[np.ndarray]], Tuple[np.ndarray, Optional[np.ndarray]]]


def pinhole_matrix(focal: float, height: int, width: int) -> np.ndarray:
    """``[3, 3]`` K with square pixels and the principal point at the image centre (W/2, H/2)."""
    return np.array([[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]])


def _make_undistorter(map_x: np.ndarray, map_y: np.ndarray) -> Remap:
    def undistort(image: np.ndarray, depth: Optional[np.ndarray]):
        out = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if depth is not None:
            # Nearest: depth values are never mixed across edges; outside the source image depth is 0 (invalid).
            depth = cv2.remap(depth, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return out, depth

    return undistort


def _target_rays(K: np.ndarray, height: int, width: int) -> np.ndarray:
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)


@dataclass(frozen=True)
class OmnidirectionalCamera:
    """Scaramuzza (OCamCalib) omnidirectional camera.

    A pixel (u, v) maps to sensor coordinates ``(x', y') = A^-1 (u - cx, v - cy)`` with the stretch matrix
    ``A = [[c, d], [e, 1]]``; its ray is ``(x', y', z(rho))`` with ``z(rho) = a0 + a1 rho + a2 rho^2 + ...`` and
    ``rho = |(x', y')|``, so the point at z-depth D is ``D (x' / z, y' / z, 1)``.
    """

    width: int
    height: int
    cx: float
    cy: float
    poly: Tuple[float, ...]
    c: float = 1.0
    d: float = 0.0
    e: float = 0.0

    @property
    def stretch(self) -> np.ndarray:
        return np.array([[self.c, self.d], [self.e, 1.0]])

    def _z(self, rho: np.ndarray) -> np.ndarray:
        return np.polynomial.polynomial.polyval(rho, self.poly)

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """Rays ``[..., 3]`` with z = 1 (so ``depth * ray`` is the point) for pixels ``uv [..., 2]``."""
        offset = np.asarray(uv, dtype=np.float64) - [self.cx, self.cy]
        sensor = offset @ np.linalg.inv(self.stretch).T
        z = self._z(np.linalg.norm(sensor, axis=-1))
        return np.concatenate([sensor / z[..., None], np.ones_like(z)[..., None]], axis=-1)

    def project(self, points: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Pixels ``[..., 2]`` of camera-frame points ``[..., 3]`` (z > 0), solving ``rho / z(rho) = r / Z``."""
        points = np.asarray(points, dtype=np.float64)
        radial = np.linalg.norm(points[..., :2], axis=-1)
        slope = radial / points[..., 2]
        rho = self.poly[0] * slope
        derivative = np.polynomial.polynomial.polyder(self.poly)
        for _ in range(iterations):  # Newton on g(rho) = rho - slope * z(rho)
            g = rho - slope * self._z(rho)
            rho = rho - g / (1 - slope * np.polynomial.polynomial.polyval(rho, derivative))
        direction = np.where(radial[..., None] > 0, points[..., :2] / np.maximum(radial, 1e-12)[..., None], 0.0)
        sensor = direction * rho[..., None]
        return sensor @ self.stretch.T + [self.cx, self.cy]

    def default_focal(self) -> float:
        """The pinhole focal length matching the image centre's scale (``a0``)."""
        return float(self.poly[0])

    def undistorter(self, K: np.ndarray, height: int, width: int) -> Remap:
        """A function remapping (image, depth) of this camera to the pinhole ``K`` at ``height x width``."""
        source = self.project(_target_rays(K, height, width)).astype(np.float32)
        return _make_undistorter(np.ascontiguousarray(source[..., 0]), np.ascontiguousarray(source[..., 1]))


C3VD_CAMERA = OmnidirectionalCamera(
    width=1350, height=1080, cx=678.5448, cy=542.9759,
    poly=(769.2436, 0.0, -8.1277e-4, 6.2567e-7, -1.1966e-9), c=0.999987, d=0.0028827, e=-0.0029632)
"""C3VD's calibration (OCamCalib, 0-based principal point; the MATLAB toolbox prints 679.54 / 543.98)."""


@dataclass(frozen=True)
class KannalaBrandtCamera:
    """Kannala-Brandt fisheye (calibu ``kb4`` = OpenCV's fisheye model): ``theta_d = theta (1 + k1 theta^2 + ...)``."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    k: Tuple[float, float, float, float]

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """Rays ``[..., 3]`` with z = 1 for pixels ``uv [..., 2]`` (valid for rays less than 90 degrees off axis)."""
        uv = np.asarray(uv, dtype=np.float64)
        flat = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), self.matrix, np.array(self.k, dtype=np.float64))
        return np.concatenate([flat.reshape(*uv.shape), np.ones(uv.shape[:-1] + (1,))], axis=-1)

    def project(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        uv, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.matrix,
                                          np.array(self.k, dtype=np.float64))
        return uv.reshape(*points.shape[:-1], 2)

    def default_focal(self) -> float:
        return float((self.fx + self.fy) / 2)

    def undistorter(self, K: np.ndarray, height: int, width: int) -> Remap:
        map_x, map_y = cv2.fisheye.initUndistortRectifyMap(self.matrix, np.array(self.k, dtype=np.float64),
                                                           np.eye(3), K, (width, height), cv2.CV_32FC1)
        return _make_undistorter(map_x, map_y)
