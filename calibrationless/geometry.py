"""The classical baseline: stereo triangulation of the object through a kinematic and camera model.

More in ``docs/modules.md`` (section ``calibrationless.geometry``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from calibrationless.features import FEATURE_NAMES, JOINT_NAMES, N_FEATURES
from drivers.description import NOMINAL_CAMERA, NOMINAL_HUMANOID, CameraIntrinsics, HumanoidGeometry, eye_pose

_LEFT_CX = FEATURE_NAMES.index("left_cx_px")
_LEFT_CY = FEATURE_NAMES.index("left_cy_px")
_RIGHT_CX = FEATURE_NAMES.index("right_cx_px")
_RIGHT_CY = FEATURE_NAMES.index("right_cy_px")
_JOINT_COLS = tuple(FEATURE_NAMES.index(f"{j}_deg") for j in JOINT_NAMES)


def projection_matrix(camera: CameraIntrinsics) -> np.ndarray:
    """The 3x4 pinhole projection ``Prj`` of an undistorted camera (eye optical frame -> pixels)."""
    return np.array(
        [
            [camera.fx_px, 0.0, camera.cx_px, 0.0],
            [0.0, camera.fy_px, camera.cy_px, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )


def se3_inv(t: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4): ``[R^T, -R^T p]`` (NaN stays NaN, nothing raises)."""
    r = t[..., :3, :3]
    p = t[..., :3, 3]
    out = np.zeros_like(t)
    out[..., :3, :3] = np.swapaxes(r, -1, -2)
    out[..., :3, 3] = -np.einsum("...ji,...j->...i", r, p)
    out[..., 3, 3] = 1.0
    return out


def _as_stack(a: np.ndarray, n: int, shape: tuple[int, ...], name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape == shape:
        a = np.broadcast_to(a, (n, *shape))
    if a.shape != (n, *shape):
        raise ValueError(f"triangulate: {name} must have shape {shape} or ({n}, {', '.join(map(str, shape))})")
    return a


def triangulate(
    uv_left_px: np.ndarray,
    uv_right_px: np.ndarray,
    root_T_eye_left: np.ndarray,
    root_T_eye_right: np.ndarray,
    camera_left: CameraIntrinsics,
    camera_right: CameraIntrinsics,
    undistort: bool = True,
) -> np.ndarray:
    """Root-frame points (N, 3) from pixel pairs (N, 2) and eye poses ((4, 4) or (N, 4, 4)).

    ``undistort`` first maps the detected (distorted) pixels to the ideal pinhole pixels of each
    camera with its own coefficients; pass False for pixels that are already undistorted.
    """
    uv_l = np.atleast_2d(np.asarray(uv_left_px, dtype=np.float64))
    uv_r = np.atleast_2d(np.asarray(uv_right_px, dtype=np.float64))
    if uv_l.shape != uv_r.shape or uv_l.shape[1] != 2:
        raise ValueError(f"triangulate: pixel arrays must both be (N, 2), got {uv_l.shape} and {uv_r.shape}")
    n = uv_l.shape[0]
    h_l = se3_inv(_as_stack(root_T_eye_left, n, (4, 4), "root_T_eye_left"))
    h_r = se3_inv(_as_stack(root_T_eye_right, n, (4, 4), "root_T_eye_right"))
    if undistort:
        ok_l = np.all(np.isfinite(uv_l), axis=1)
        ok_r = np.all(np.isfinite(uv_r), axis=1)
        uv_l = uv_l.copy()
        uv_r = uv_r.copy()
        if ok_l.any():
            uv_l[ok_l] = camera_left.undistort_pixels(uv_l[ok_l])
        if ok_r.any():
            uv_r[ok_r] = camera_right.undistort_pixels(uv_r[ok_r])
    rows = []
    for uv, h, cam in ((uv_l, h_l, camera_left), (uv_r, h_r, camera_right)):
        prj = np.broadcast_to(projection_matrix(cam), (n, 3, 4)).copy()
        prj[:, 0, 2] -= uv[:, 0]
        prj[:, 1, 2] -= uv[:, 1]
        # The third row (0 0 0 0 after the subtraction) carries no equation.
        rows.append((prj @ h)[:, :2, :])
    a_full = np.concatenate(rows, axis=1)  # (N, 4, 4): [A | a4] for homogeneous [x y z 1]
    a = a_full[:, :, :3]
    b = -a_full[:, :, 3]
    out = np.full((n, 3), np.nan)
    ok = np.all(np.isfinite(a_full.reshape(n, -1)), axis=1)
    if ok.any():
        out[ok] = (np.linalg.pinv(a[ok]) @ b[ok][:, :, None])[:, :, 0]
    return out


def joints_from_features(row: np.ndarray) -> dict[str, float]:
    """The named joint angles (deg) of one 21-value feature vector."""
    return {name: float(row[col]) for name, col in zip(JOINT_NAMES, _JOINT_COLS, strict=True)}


class GeometricLocaliser:
    """Triangulation behind the learned localiser's interface: 21 features in, root-frame metres out."""

    def __init__(
        self,
        humanoid_geometry: HumanoidGeometry = NOMINAL_HUMANOID,
        camera_left: CameraIntrinsics = NOMINAL_CAMERA,
        camera_right: CameraIntrinsics = NOMINAL_CAMERA,
        name: str = "geometric",
    ) -> None:
        self.geometry = humanoid_geometry
        self.camera_left = camera_left
        self.camera_right = camera_right
        self.name = name

    @classmethod
    def nominal(cls) -> GeometricLocaliser:
        """The robot as its CAD model and the nominal camera describe it."""
        return cls(NOMINAL_HUMANOID, NOMINAL_CAMERA, NOMINAL_CAMERA, name="geometric_nominal")

    def eye_poses(self, joints_deg: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """``(root_T_eye_left, root_T_eye_right)`` at the given encoder angles."""
        return (
            eye_pose(self.geometry, joints_deg, "left"),
            eye_pose(self.geometry, joints_deg, "right"),
        )

    def predict_one(self, features: np.ndarray) -> np.ndarray:
        """One (21,) vector -> (3,) metres (the control-loop call of the learned runtime)."""
        x = np.asarray(features, dtype=np.float64)
        if x.shape != (N_FEATURES,):
            raise ValueError(f"GeometricLocaliser.predict_one: expected shape ({N_FEATURES},), got {x.shape}")
        return self.predict(x)[0]

    def extrapolated(self, features: np.ndarray) -> np.ndarray:
        """(N,) bool: rows the model cannot triangulate (a value not finite). A kinematic model has
        no training range, so nothing else counts as extrapolation."""
        f = np.atleast_2d(np.asarray(features, dtype=np.float64))
        return ~np.all(np.isfinite(f), axis=1)

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(N, 21) or (21,) raw features -> (N, 3) root-frame positions in metres (NaN where a row is
        not finite)."""
        f = np.atleast_2d(np.asarray(features, dtype=np.float64))
        if f.ndim != 2 or f.shape[1] != N_FEATURES:
            raise ValueError(f"GeometricLocaliser.predict: features must be (N, {N_FEATURES}), got {f.shape}")
        n = f.shape[0]
        t_l = np.empty((n, 4, 4))
        t_r = np.empty((n, 4, 4))
        for i in range(n):
            if np.all(np.isfinite(f[i, list(_JOINT_COLS)])):
                t_l[i], t_r[i] = self.eye_poses(joints_from_features(f[i]))
            else:
                t_l[i] = t_r[i] = np.nan
        return triangulate(
            f[:, [_LEFT_CX, _LEFT_CY]],
            f[:, [_RIGHT_CX, _RIGHT_CY]],
            t_l,
            t_r,
            self.camera_left,
            self.camera_right,
        )


# --------------------------------------------------------------------------------------------------
# The baseline a calibrating lab runs: calibrated cameras on the nominal kinematics.


class CalibratedGeometricLocaliser(GeometricLocaliser):
    """Triangulation with a stereo calibration's cameras on the nominal (CAD) kinematics.

    The calibration gives each eye's intrinsics and lens distortion, and the right camera's pose
    in the left one's frame at the head pose of the calibration. The kinematic model moves the
    eyes; the stereo extrinsics enter as a fixed correction of the right eye's optical frame,
    ``E = inv(left_T_right_model(q_cal)) @ left_T_right_calibrated``, so that at the calibration
    pose the model's stereo geometry is the calibrated one and at other poses the eyes turn about
    the model's axes (a vergence zero error or a camera mounted slightly askew is a fixed rotation
    of the right eye relative to the left). ``stereo_extrinsics=False`` uses the intrinsics only.
    """

    def __init__(
        self,
        calibration,  # calibrationless.camera_calibration.StereoCalibration
        humanoid_geometry: HumanoidGeometry = NOMINAL_HUMANOID,
        stereo_extrinsics: bool = True,
        name: str = "geometric_calibrated",
    ) -> None:
        super().__init__(humanoid_geometry, calibration.cameras["left"], calibration.cameras["right"], name=name)
        self.calibration = calibration
        self.right_correction = np.eye(4)
        if stereo_extrinsics:
            q = {**{n: 0.0 for n in JOINT_NAMES}, **calibration.joints_deg}
            left = eye_pose(humanoid_geometry, q, "left")
            right = eye_pose(humanoid_geometry, q, "right")
            model_left_T_right = se3_inv(left) @ right
            self.right_correction = se3_inv(model_left_T_right) @ np.asarray(calibration.left_T_right, dtype=float)

    def eye_poses(self, joints_deg: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        left, right = super().eye_poses(joints_deg)
        return left, right @ self.right_correction


def oracle_localiser(instance) -> GeometricLocaliser:
    """The floor the sensors allow: triangulation with a simulated instance's TRUE kinematics and
    cameras (scoring code only: the truth never drives anything)."""
    cams = instance.true_cameras()
    return GeometricLocaliser(instance.true_humanoid_geometry(), cams["left"], cams["right"], name="geometric_oracle")
