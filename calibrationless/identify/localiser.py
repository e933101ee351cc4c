"""The ``geometric-identified`` localiser: triangulation through the identified robot model.

The same interface as the learned runtime and ``GeometricLocaliser`` (21 features in, metres out),
with the calibration file's joint offsets, per-eye cameras and mounting rotations. By default it
answers in the frame the calibration's targets were in (like a learned model, which answers in its
training targets' frame); ``frame="root"`` gives the humanoid's root frame (what a reach needs).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from calibrationless.features import N_FEATURES
from calibrationless.geometry import GeometricLocaliser, se3_inv, triangulate
from calibrationless.identify.calibration import Calibration
from calibrationless.identify.fit import joints_from_features, pixels_from_features
from calibrationless.identify.model import eye_poses_batch


class IdentifiedLocaliser(GeometricLocaliser):
    def __init__(self, calibration: Calibration, frame: str = "target", name: str = "geometric_identified") -> None:
        if frame not in ("target", "root"):
            raise ValueError(f"IdentifiedLocaliser: frame must be 'target' or 'root', not {frame!r}")
        super().__init__(calibration.geometry(), calibration.camera("left"), calibration.camera("right"), name=name)
        self.calibration = calibration
        self.frame = frame
        self._mounts = {eye: calibration.mount(eye) for eye in ("left", "right")}
        self._out_T_root = se3_inv(calibration.root_T_target) if frame == "target" else np.eye(4)

    @classmethod
    def load(cls, path: str | os.PathLike, frame: str = "target") -> IdentifiedLocaliser:
        return cls(Calibration.load(path), frame=frame)

    def eye_poses(self, joints_deg: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        j = {k: np.array([float(v)]) for k, v in joints_deg.items()}
        return tuple(eye_poses_batch(self.geometry, j, eye, self._mounts[eye])[0] for eye in ("left", "right"))

    def predict(self, features: np.ndarray) -> np.ndarray:
        f = np.atleast_2d(np.asarray(features, dtype=np.float64))
        if f.ndim != 2 or f.shape[1] != N_FEATURES:
            raise ValueError(f"IdentifiedLocaliser.predict: features must be (N, {N_FEATURES}), got {f.shape}")
        ok = np.all(np.isfinite(f), axis=1)
        out = np.full((f.shape[0], 3), np.nan)
        if not ok.any():
            return out
        fo = f[ok]
        j = joints_from_features(fo)
        uv = pixels_from_features(fo)
        t_l, t_r = (eye_poses_batch(self.geometry, j, eye, self._mounts[eye]) for eye in ("left", "right"))
        p = triangulate(uv[:, :2], uv[:, 2:], t_l, t_r, self.camera_left, self.camera_right)
        out[ok] = p @ self._out_T_root[:3, :3].T + self._out_T_root[:3, 3]
        return out
