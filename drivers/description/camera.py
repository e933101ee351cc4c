"""The camera model: a pinhole with OpenCV's radial-tangential lens distortion, its nominal values,
and projection of root-frame points through an eye pose.

Eye frames are optical frames: z forward along the optical axis, x image-right, y image-down.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from drivers.description.spatial import invert_transform


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole camera with OpenCV's radial-tangential distortion (k1, k2, p1, p2, k3).

    Pixel (u, v): u to the right, v down, (0, 0) the centre of the top-left pixel (OpenCV).
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    width_px: int = 640
    height_px: int = 480

    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    def dist_coeffs(self) -> np.ndarray:
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def has_distortion(self) -> bool:
        return any(v != 0.0 for v in (self.k1, self.k2, self.p1, self.p2, self.k3))

    def without_distortion(self) -> CameraIntrinsics:
        return replace(self, k1=0.0, k2=0.0, p1=0.0, p2=0.0, k3=0.0)

    # normalised coordinates ------------------------------------------------------------------------

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Ideal normalised coordinates (N,2) -> distorted normalised coordinates (N,2)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return np.stack([xd, yd], axis=1)

    def undistort_normalized(self, xy_d: np.ndarray, iterations: int = 30) -> np.ndarray:
        """Distorted normalised coordinates (N,2) -> ideal ones, by Newton's method (to ~1e-12)."""
        xy_d = np.asarray(xy_d, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return xy_d.copy()
        k1, k2, k3, p1, p2 = self.k1, self.k2, self.k3, self.p1, self.p2
        x, y = xy_d[:, 0].copy(), xy_d[:, 1].copy()
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
            fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xy_d[:, 0]
            fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - xy_d[:, 1]
            j11 = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
            j12 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
            j21 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
            j22 = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
            det = j11 * j22 - j12 * j21
            dx = (j22 * fx - j12 * fy) / det
            dy = (-j21 * fx + j11 * fy) / det
            x -= dx
            y -= dy
            if np.all(np.abs(dx) + np.abs(dy) < 1e-14):
                break
        return np.stack([x, y], axis=1)

    # pixels -------------------------------------------------------------------------------------

    def project(self, points_eye: np.ndarray) -> np.ndarray:
        """Points in the eye (optical) frame (N,3) -> distorted pixels (N,2); NaN behind the camera."""
        pts = np.asarray(points_eye, dtype=float).reshape(-1, 3)
        z = pts[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pts[:, :2] / z[:, None]
        xy[z <= 0] = np.nan
        xy_d = self.distort_normalized(xy)
        return np.stack([self.fx_px * xy_d[:, 0] + self.cx_px, self.fy_px * xy_d[:, 1] + self.cy_px], axis=1)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N,2) -> the pixels an ideal pinhole camera with the same K would see."""
        xy = self.pixels_to_normalized(uv)
        return np.stack([self.fx_px * xy[:, 0] + self.cx_px, self.fy_px * xy[:, 1] + self.cy_px], axis=1)

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N,2) -> ideal normalised coordinates (x/z, y/z) (N,2)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        xy_d = np.stack([(uv[:, 0] - self.cx_px) / self.fx_px, (uv[:, 1] - self.cy_px) / self.fy_px], axis=1)
        return self.undistort_normalized(xy_d)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit viewing rays (N,3) in the eye frame through distorted pixels."""
        xy = self.pixels_to_normalized(uv)
        r = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    def to_dict(self) -> dict[str, float | int]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


NOMINAL_CAMERA = CameraIntrinsics(445.0, 445.0, 320.0, 240.0)


def project_root_points(
    cam: CameraIntrinsics, root_T_eye: np.ndarray, points_root: Iterable[Sequence[float]] | np.ndarray
) -> np.ndarray:
    """Project root-frame points (N,3) through an eye pose and intrinsics to distorted pixels (N,2)."""
    pts = np.asarray(points_root, dtype=float).reshape(-1, 3)
    eye_T_root = invert_transform(np.asarray(root_T_eye, dtype=float))
    pe = pts @ eye_T_root[:3, :3].T + eye_T_root[:3, 3]
    return cam.project(pe)
