"""calibrate-cameras: the checkerboard calibration on the simulated workcell, its file, its localiser."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calibrationless.camera_calibration import (
    BoardSpec,
    CalibrationError,
    CalibrationFileError,
    StereoCalibration,
    StereoView,
    calibrate_stereo,
)
from calibrationless.geometry import CalibratedGeometricLocaliser, GeometricLocaliser
from drivers import description as kin


def _synthetic_views(cam_l: kin.CameraIntrinsics, cam_r: kin.CameraIntrinsics, right_T_left: np.ndarray,
                     board: BoardSpec, n: int, seed: int) -> list[StereoView]:
    rng = np.random.default_rng(seed)
    obj = board.object_points().astype(np.float64)
    views = []
    while len(views) < n:
        rvec = np.array([np.pi, 0.0, 0.0]) + rng.normal(0, 0.35, 3)
        r, _ = cv2.Rodrigues(rvec)
        centre = obj.mean(axis=0)
        t = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), rng.uniform(0.35, 0.55)]) - r @ centre
        pts_l, _ = cv2.projectPoints(obj, cv2.Rodrigues(r)[0], t, cam_l.camera_matrix(), cam_l.dist_coeffs())
        r2 = right_T_left[:3, :3] @ r
        t2 = right_T_left[:3, :3] @ t + right_T_left[:3, 3]
        pts_r, _ = cv2.projectPoints(obj, cv2.Rodrigues(r2)[0], t2, cam_r.camera_matrix(), cam_r.dist_coeffs())
        pl, pr = pts_l.reshape(-1, 2), pts_r.reshape(-1, 2)
        inside = all(np.all((p >= 5) & (p <= [635, 475])) for p in (pl, pr))
        if inside:
            noise = rng.normal(0, 0.1, (2, *pl.shape))
            views.append(StereoView((pl + noise[0]).astype(np.float32), (pr + noise[1]).astype(np.float32),
                                    {"eyes_vergence": 10.0}))
    return views


def test_calibrate_stereo_recovers_known_cameras_and_extrinsics() -> None:
    board = BoardSpec()
    cam_l = kin.CameraIntrinsics(410.0, 412.0, 330.0, 236.0, -0.30, 0.09, 0.001, -0.0005)
    cam_r = kin.CameraIntrinsics(430.0, 429.0, 312.0, 245.0, -0.32, 0.10, -0.001, 0.0004)
    right_T_left = kin.translation(-0.068, 0.001, 0.002) @ kin.rot_y(np.radians(-9.0))
    views = _synthetic_views(cam_l, cam_r, right_T_left, board, 15, seed=1)
    cal = calibrate_stereo(views, board, (640, 480))
    for got, true in ((cal.cameras["left"], cam_l), (cal.cameras["right"], cam_r)):
        np.testing.assert_allclose([got.fx_px, got.fy_px, got.cx_px, got.cy_px],
                                   [true.fx_px, true.fy_px, true.cx_px, true.cy_px], atol=1.5)
        np.testing.assert_allclose([got.k1, got.k2], [true.k1, true.k2], atol=0.02)
    assert max(cal.rms_px.values()) < 0.3
    d = right_T_left @ cal.left_T_right  # identity when exact
    assert np.linalg.norm(d[:3, 3]) < 1e-3
    assert np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))) < 0.3
    assert cal.joints_deg == {"eyes_vergence": 10.0}


def test_too_few_views_is_one_clear_error() -> None:
    with pytest.raises(CalibrationError, match="3 usable views, at least 8"):
        calibrate_stereo([StereoView(np.zeros((54, 2)), np.zeros((54, 2)))] * 3, BoardSpec(), (640, 480))


def _calibration() -> StereoCalibration:
    cams = {"left": kin.NOMINAL_CAMERA, "right": kin.NOMINAL_CAMERA}
    return StereoCalibration(cams, kin.translation(0.068, 0.0, 0.0), {"eyes_vergence": 8.0},
                             {"left": 0.2, "right": 0.3, "stereo": 0.25}, 20, BoardSpec())


def test_calibration_file_round_trip_and_validation(tmp_path) -> None:
    path = tmp_path / "cal.json"
    cal = _calibration()
    cal.save(path)
    back = StereoCalibration.load(path)
    assert back.to_dict() == cal.to_dict()
    raw = json.loads(path.read_text())
    bad = dict(raw, version=99)
    path.write_text(json.dumps(bad))
    with pytest.raises(CalibrationFileError, match=r"cal.json: field 'version' must be 1"):
        StereoCalibration.load(path)
    bad = json.loads(json.dumps(raw))
    bad["cameras"]["left"]["fx_px"] = "wide"
    path.write_text(json.dumps(bad))
    with pytest.raises(CalibrationFileError, match=r"field 'cameras.left.fx_px' must be a finite number"):
        StereoCalibration.load(path)
    bad = json.loads(json.dumps(raw))
    bad["left_T_right"][0][0] = 2.0
    path.write_text(json.dumps(bad))
    with pytest.raises(CalibrationFileError, match="left_T_right' is not a rigid transform"):
        StereoCalibration.load(path)
    path.write_text("{")
    with pytest.raises(CalibrationFileError, match="not valid JSON"):
        StereoCalibration.load(path)


def test_calibrated_localiser_matches_the_model_at_the_calibration_pose() -> None:
    """With the model's own stereo geometry as the calibration, the correction is the identity."""
    q = {n: 0.0 for n in kin.HUMANOID_JOINT_NAMES}
    q.update({"neck_pitch": -20.0, "eyes_tilt": -10.0, "eyes_vergence": 12.0})
    left = kin.eye_pose(kin.NOMINAL_HUMANOID, q, "left")
    right = kin.eye_pose(kin.NOMINAL_HUMANOID, q, "right")
    cal = _calibration()
    cal.left_T_right = np.linalg.inv(left) @ right
    cal.joints_deg = q
    loc = CalibratedGeometricLocaliser(cal)
    np.testing.assert_allclose(loc.right_correction, np.eye(4), atol=1e-9)
    q2 = dict(q, eyes_vergence=20.0, eyes_version=5.0)
    for a, b in zip(loc.eye_poses(q2), GeometricLocaliser.nominal().eye_poses(q2), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_calibrate_cameras_on_the_simulated_workcell(tmp_path, capsys) -> None:
    """The whole command: board shown in the simulated world, corners through the camera drivers,
    OpenCV calibration; the calibrated cameras match the instance's true ones."""
    from sim_devices.instance import RobotInstance
    from tools.calibrate_cameras import main

    out = tmp_path / "cal.json"
    rc = main(["--devices", "sim", "--out", str(out), "--views", "10", "--instance-seed", "3", "--quiet"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "reprojection rms px" in printed and "stereo - truth (sim)" in printed
    cal = StereoCalibration.load(out)
    assert cal.views == 10
    assert max(cal.rms_px.values()) < 1.0
    true = RobotInstance.sample(3).true_cameras()
    for eye in ("left", "right"):
        c, t = cal.cameras[eye], true[eye]
        assert abs(c.fx_px - t.fx_px) < 0.015 * t.fx_px
        assert abs(c.fy_px - t.fy_px) < 0.015 * t.fy_px
        assert abs(c.cx_px - t.cx_px) < 5.0 and abs(c.cy_px - t.cy_px) < 5.0
        assert abs(c.k1 - t.k1) < 0.03


def test_bad_arguments_are_one_line_errors(tmp_path, capsys) -> None:
    from tools.calibrate_cameras import main

    assert main(["--out", str(tmp_path / "c.json"), "--board", "9by6"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--board" in err
    assert main(["--out", str(tmp_path / "nowhere" / "c.json")]) == 2
    assert "folder does not exist" in capsys.readouterr().err
