"""Stereo camera calibration from checkerboard views, and the calibration file it writes.

What a lab does before it trusts a triangulation: corners found with OpenCV in many views of a
printed board (``detect_corners``), ``cv2.calibrateCamera`` per eye (intrinsics and lens
distortion), then ``cv2.stereoCalibrate`` with those intrinsics fixed (the right camera's pose in
the left one's frame, at the head pose of the views). ``StereoCalibration`` is the result; it is
saved as a versioned JSON file and loaded with every field checked (one-line errors naming it).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from calibrationless.files import check_header, read_json, write_atomic
from drivers.description import CameraIntrinsics

CALIBRATION_KIND = "stereo_camera_calibration"
CALIBRATION_VERSION = 1
EYES = ("left", "right")


class CalibrationError(ValueError):
    """Too few usable views, or a calibration that did not converge."""


class CalibrationFileError(ValueError):
    """A calibration file that cannot be read (the message names the file and the field)."""


@dataclass(frozen=True)
class BoardSpec:
    """A checkerboard: ``inner_cols`` x ``inner_rows`` inner corners, squares of ``square_m``."""

    inner_cols: int = 9
    inner_rows: int = 6
    square_m: float = 0.025

    def validate(self) -> None:
        if self.inner_cols < 3 or self.inner_rows < 3:
            raise ValueError(f"board: at least 3x3 inner corners, got {self.inner_cols}x{self.inner_rows}")
        if not (math.isfinite(self.square_m) and self.square_m > 0):
            raise ValueError(f"board: square_m must be > 0, got {self.square_m}")

    @property
    def pattern_size(self) -> tuple[int, int]:
        return (self.inner_cols, self.inner_rows)

    def object_points(self) -> np.ndarray:
        """(N, 3) float32 corner positions in the board frame (m), in OpenCV's row-major corner order."""
        grid = np.mgrid[0 : self.inner_cols, 0 : self.inner_rows].T.reshape(-1, 2)
        pts = np.zeros((grid.shape[0], 3), np.float32)
        pts[:, :2] = grid * self.square_m
        return pts


def detect_corners(image: np.ndarray, board: BoardSpec) -> np.ndarray | None:
    """Sub-pixel inner corners (N, 2) float32 of ``board`` in a BGR or grey image, or None if not all found."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(grey, board.pattern_size, flags=flags)
    if not found or corners is None:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria)
    return corners.reshape(-1, 2).astype(np.float32)


@dataclass
class StereoView:
    """One board pose seen by both eyes: the corners in each image, and the head's encoders then."""

    left_px: np.ndarray
    right_px: np.ndarray
    joints_deg: dict[str, float] = field(default_factory=dict)


@dataclass
class StereoCalibration:
    """Calibrated intrinsics per eye and the right camera's pose in the left camera's frame."""

    cameras: dict[str, CameraIntrinsics]
    left_T_right: np.ndarray  # (4, 4): right optical frame -> left optical frame
    joints_deg: dict[str, float]  # the head pose at which ``left_T_right`` holds
    rms_px: dict[str, float]  # reprojection RMS: "left", "right", "stereo"
    views: int
    board: BoardSpec

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": CALIBRATION_KIND,
            "version": CALIBRATION_VERSION,
            "board": {"inner_cols": self.board.inner_cols, "inner_rows": self.board.inner_rows,
                      "square_m": self.board.square_m},
            "views": int(self.views),
            "rms_px": {k: round(float(v), 6) for k, v in self.rms_px.items()},
            "cameras": {eye: {k: (round(float(v), 9) if isinstance(v, float) else v)
                              for k, v in _camera_dict(self.cameras[eye]).items()} for eye in EYES},
            "left_T_right": [[round(float(v), 9) for v in row] for row in self.left_T_right],
            "joints_deg": {k: round(float(v), 6) for k, v in sorted(self.joints_deg.items())},
        }

    def save(self, path: Path) -> None:
        write_atomic(path, json.dumps(self.to_dict(), indent=2) + "\n")  # a half-written file never replaces a good one

    @classmethod
    def load(cls, path: Path) -> StereoCalibration:
        raw = read_json(path, CalibrationFileError, "calibration file")
        return cls.from_dict(raw, str(path))

    @classmethod
    def from_dict(cls, raw: Any, source: str = "calibration") -> StereoCalibration:
        def fail(name: str, what: str) -> CalibrationFileError:
            return CalibrationFileError(f"{source}: field '{name}' {what}")

        check_header(raw, source, CalibrationFileError, {"kind": CALIBRATION_KIND, "version": CALIBRATION_VERSION})
        for key in ("board", "views", "rms_px", "cameras", "left_T_right", "joints_deg"):
            if key not in raw:
                raise fail(key, "is missing")
        b = raw["board"]
        if not isinstance(b, dict):
            raise fail("board", "must be an object")
        try:
            board = BoardSpec(int(b["inner_cols"]), int(b["inner_rows"]), float(b["square_m"]))
            board.validate()
        except (KeyError, TypeError, ValueError) as exc:
            raise fail("board", f"is not a valid board ({exc})") from None
        views = raw["views"]
        if not isinstance(views, int) or views < 1:
            raise fail("views", f"must be a positive integer, got {views!r}")
        rms = _float_map(raw["rms_px"], "rms_px", fail)
        for k in ("left", "right", "stereo"):
            if k not in rms or rms[k] < 0:
                raise fail(f"rms_px.{k}", "must be a number >= 0")
        cams_raw = raw["cameras"]
        if not isinstance(cams_raw, dict) or set(cams_raw) != set(EYES):
            raise fail("cameras", "must hold exactly 'left' and 'right'")
        cameras = {eye: _camera_from(cams_raw[eye], f"cameras.{eye}", fail) for eye in EYES}
        t = np.asarray(raw["left_T_right"], dtype=object)
        try:
            t = np.asarray(raw["left_T_right"], dtype=np.float64)
        except (TypeError, ValueError):
            raise fail("left_T_right", "must be a 4x4 matrix of numbers") from None
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise fail("left_T_right", "must be a finite 4x4 matrix")
        r = t[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or not np.allclose(t[3], [0, 0, 0, 1]):
            raise fail("left_T_right", "is not a rigid transform")
        joints = _float_map(raw["joints_deg"], "joints_deg", fail)
        return cls(cameras, t, joints, rms, views, board)


def _camera_dict(cam: CameraIntrinsics) -> dict[str, Any]:
    return {"fx_px": cam.fx_px, "fy_px": cam.fy_px, "cx_px": cam.cx_px, "cy_px": cam.cy_px, "k1": cam.k1,
            "k2": cam.k2, "p1": cam.p1, "p2": cam.p2, "k3": cam.k3, "width_px": int(cam.width_px),
            "height_px": int(cam.height_px)}


def _float_map(raw: Any, name: str, fail) -> dict[str, float]:
    if not isinstance(raw, dict):
        raise fail(name, "must be an object of numbers")
    out = {}
    for k, v in raw.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise fail(f"{name}.{k}", f"must be a finite number, got {v!r}")
        out[str(k)] = float(v)
    return out


def _camera_from(raw: Any, name: str, fail) -> CameraIntrinsics:
    if not isinstance(raw, dict):
        raise fail(name, "must be an object")
    values: dict[str, Any] = {}
    for key in ("fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2", "p1", "p2", "k3", "width_px", "height_px"):
        if key not in raw:
            raise fail(f"{name}.{key}", "is missing")
        v = raw[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise fail(f"{name}.{key}", f"must be a finite number, got {v!r}")
        values[key] = int(v) if key.endswith("_px") and key.startswith(("width", "height")) else float(v)
    extra = set(raw) - set(values)
    if extra:
        raise fail(f"{name}.{sorted(extra)[0]}", "is not a camera parameter")
    for key in ("fx_px", "fy_px", "width_px", "height_px"):
        if values[key] <= 0:
            raise fail(f"{name}.{key}", f"must be > 0, got {values[key]}")
    return CameraIntrinsics(**values)


def _intrinsics(k: np.ndarray, d: np.ndarray, size: tuple[int, int]) -> CameraIntrinsics:
    d = np.asarray(d, dtype=np.float64).reshape(-1)
    d = np.concatenate([d, np.zeros(max(0, 5 - d.size))])
    return CameraIntrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), float(d[0]),
                            float(d[1]), float(d[2]), float(d[3]), float(d[4]), int(size[0]), int(size[1]))


def calibrate_stereo(
    views: Sequence[StereoView], board: BoardSpec, image_size_px: tuple[int, int], min_views: int = 8
) -> StereoCalibration:
    """``cv2.calibrateCamera`` per eye, then ``cv2.stereoCalibrate`` with the intrinsics fixed.

    The lens model is OpenCV's (k1, k2, p1, p2) with k3 fixed at zero: with a few dozen views of a
    board the sixth-order term only fits noise. ``joints_deg`` of the result is the head pose of the
    first view (the views are taken with the head still).
    """
    board.validate()
    if len(views) < min_views:
        raise CalibrationError(f"calibration: {len(views)} usable views, at least {min_views} needed")
    obj = board.object_points()
    objs = [obj] * len(views)
    size = (int(image_size_px[0]), int(image_size_px[1]))
    flags = cv2.CALIB_FIX_K3
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-9)
    cams: dict[str, CameraIntrinsics] = {}
    mats: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    rms: dict[str, float] = {}
    for eye in EYES:
        pts = [np.asarray(v.left_px if eye == "left" else v.right_px, np.float32).reshape(-1, 1, 2) for v in views]
        err, k, d, _, _ = cv2.calibrateCamera(objs, pts, size, None, None, flags=flags, criteria=criteria)
        if not (math.isfinite(err) and np.all(np.isfinite(k)) and np.all(np.isfinite(d))):
            raise CalibrationError(f"calibration: calibrateCamera did not converge for the {eye} eye")
        rms[eye] = float(err)
        mats[eye] = (k, d)
        cams[eye] = _intrinsics(k, d, size)
    pl = [np.asarray(v.left_px, np.float32).reshape(-1, 1, 2) for v in views]
    pr = [np.asarray(v.right_px, np.float32).reshape(-1, 1, 2) for v in views]
    (kl, dl), (kr, dr) = mats["left"], mats["right"]
    err, _, _, _, _, r, t, _, _ = cv2.stereoCalibrate(objs, pl, pr, kl, dl, kr, dr, size,
                                                      flags=cv2.CALIB_FIX_INTRINSIC, criteria=criteria)
    if not (math.isfinite(err) and np.all(np.isfinite(r)) and np.all(np.isfinite(t))):
        raise CalibrationError("calibration: stereoCalibrate did not converge")
    rms["stereo"] = float(err)
    right_T_left = np.eye(4)
    right_T_left[:3, :3] = r
    right_T_left[:3, 3] = np.asarray(t).reshape(3)
    left_T_right = np.linalg.inv(right_T_left)
    left_T_right[3] = [0.0, 0.0, 0.0, 1.0]
    joints = dict(views[0].joints_deg)
    return StereoCalibration(cams, left_T_right, joints, rms, len(views), board)


def summary(cal: StereoCalibration) -> Mapping[str, Any]:
    """The figures a person checks after a calibration (pixels, metres)."""
    return {
        "views": cal.views,
        "rms_px": dict(cal.rms_px),
        "baseline_m": float(np.linalg.norm(cal.left_T_right[:3, 3])),
        **{f"{eye}_f_c_px": (cal.cameras[eye].fx_px, cal.cameras[eye].fy_px, cal.cameras[eye].cx_px,
                              cal.cameras[eye].cy_px) for eye in EYES},
    }
