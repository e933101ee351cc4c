"""Robot instances: seeded, realistic in size, saved and loaded exactly, bad files refused clearly."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from drivers import description as kin
from sim_devices.instance import InstanceFileError, RobotInstance


def test_same_seed_same_robot_other_seed_other_robot():
    a, b, c = RobotInstance.sample(7), RobotInstance.sample(7), RobotInstance.sample(8)
    assert a == b
    assert a.to_json() == b.to_json()
    assert a != c
    assert a.joint_offsets_deg != c.joint_offsets_deg


def test_nominal_instance_is_the_nominal_model():
    n = RobotInstance.nominal()
    assert n.true_humanoid_geometry() == kin.NOMINAL_HUMANOID
    assert n.true_cameras() == {"left": kin.NOMINAL_CAMERA, "right": kin.NOMINAL_CAMERA}
    np.testing.assert_allclose(n.true_placer_base(), kin.NOMINAL_LAYOUT.root_T_katana_base())


def test_sampled_differences_have_the_real_robot_sizes():
    for seed in range(5):
        inst = RobotInstance.sample(seed)
        s = inst.severity
        assert 0.0 <= s <= 1.0
        head = [abs(inst.joint_offsets_deg[n]) for n in ("neck_yaw", "left_eye_pan", "neck_roll")]
        assert all(0.6 * (0.05 + 1.95 * s) - 1e-9 <= v <= 0.05 + 1.95 * s + 1e-9 for v in head)
        assert abs(inst.joint_offsets_deg["eyes_vergence"]) <= 0.05 + 5.95 * s + 1e-9
        # neck pitch and eye tilt err the same way (their sum is what the real iCub shows)
        assert np.sign(inst.joint_offsets_deg["neck_pitch"]) == np.sign(inst.joint_offsets_deg["eyes_tilt"])
        assert all(abs(inst.joint_offsets_deg[n]) <= 0.6 for n in kin.TORSO_JOINT_NAMES)
        errs = np.array(list(inst.link_errors_m.values()))
        assert len(errs) == 17 and np.all(np.abs(errs) <= 0.004) and 0.0005 < np.std(errs) < 0.004
        for eye, cam in inst.true_cameras().items():
            assert 365.0 < cam.fx_px < 460.0, eye
            assert math.hypot(cam.cx_px - 320.0, cam.cy_px - 240.0) <= 45.0
            assert -0.36 < cam.k1 < -0.28 and 0.06 < cam.k2 < 0.10
        nominal_base = kin.NOMINAL_LAYOUT.root_T_katana_base()
        true_base = inst.true_placer_base()
        assert 0.003 <= np.linalg.norm(true_base[:3, 3] - nominal_base[:3, 3]) <= 0.007
        cos_angle = (np.trace(nominal_base[:3, :3].T @ true_base[:3, :3]) - 1.0) / 2.0
        assert 0.6 <= math.degrees(math.acos(min(1.0, cos_angle))) <= 1.4
        # the link errors reach the geometry (e.g. the baseline)
        geom = inst.true_humanoid_geometry()
        baseline = geom.right_eye_links[0].d_m - geom.left_eye_links[0].d_m
        assert baseline == pytest.approx(0.068 + inst.link_errors_m["right_eye_links.0.d_m"]
                                         - inst.link_errors_m["left_eye_links.0.d_m"])


def test_json_round_trip_is_exact(tmp_path):
    inst = RobotInstance.sample(123)
    path = inst.save(tmp_path / "robot.json")
    back = RobotInstance.load(path)
    assert back == inst
    assert back.to_json() == inst.to_json()
    assert RobotInstance.from_json(RobotInstance.nominal().to_json()) == RobotInstance.nominal()


def test_missing_file_names_the_file(tmp_path):
    with pytest.raises(InstanceFileError, match="nothere.json: robot instance file not found"):
        RobotInstance.load(tmp_path / "nothere.json")


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.pop("cameras"), "field 'cameras' is missing"),
        (lambda d: d["cameras"]["left"].update(fx_px="wide"), "field 'cameras.left.fx_px' must be a finite number"),
        (lambda d: d["cameras"]["right"].pop("k1"), "field 'cameras.right.k1' is missing"),
        (lambda d: d["joint_offsets_deg"].update(elbow=1.0), "field 'joint_offsets_deg.elbow' is not a known name"),
        (lambda d: d.update(placer_xyz_error_m=[0.0, 0.1]), "field 'placer_xyz_error_m' must be a list of 3"),
        (lambda d: d.update(version=99), "field 'version' must be one of 1, 2, got 99"),
        (lambda d: d.update(session=-1), "field 'session' must be a non-negative integer"),
        (lambda d: d["katana_link_errors_m"].update(link9_m=0.1), "field 'katana_link_errors_m.link9_m' is not a "),
        (lambda d: d["spec"].update(focal_shrink="x"), "field 'spec.focal_shrink' must be a list of 2 numbers"),
        (lambda d: d["layout"].pop("table_top_z_m"), "field 'layout.table_top_z_m' is missing"),
        (lambda d: d.update(seed="x"), "field 'seed' must be an integer"),
    ],
)
def test_malformed_files_name_the_field(tmp_path, mutate, message):
    data = json.loads(RobotInstance.sample(1).to_json())
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InstanceFileError) as info:
        RobotInstance.load(path)
    text = str(info.value)
    assert "\n" not in text and str(path) in text and message in text


def test_not_json_is_a_clear_error(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"format": "robot-instance",\n  oops')
    with pytest.raises(InstanceFileError, match=r"broken.json: not valid JSON \(line 2"):
        RobotInstance.load(path)
    assert issubclass(InstanceFileError, ValueError)


def test_the_offsets_span_nearly_calibrated_robots_to_the_real_icub():
    instances = [RobotInstance.sample(seed) for seed in range(40)]
    sev = np.array([i.severity for i in instances])
    verg = np.array([abs(i.joint_offsets_deg["eyes_vergence"]) for i in instances])
    tilt = np.array([abs(i.joint_offsets_deg["neck_pitch"] + i.joint_offsets_deg["eyes_tilt"]) for i in instances])
    fx = np.array([c.fx_px for i in instances for c in i.true_cameras().values()])
    assert sev.min() < 0.1 and sev.max() > 0.9
    assert verg.min() < 0.5 and verg.max() > 4.0  # nearly calibrated .. the real iCub's 4-8 deg
    assert tilt.min() < 0.5 and tilt.max() > 5.5  # .. about 7 deg
    assert fx.min() < 395.0 and fx.max() > 435.0  # .. 372-419 px against 445


def test_placer_seating_and_session_errors_are_drawn_per_calibration_grasp_and_session():
    inst = RobotInstance.sample(11)
    geom = inst.true_katana_geometry()
    for name in ("link2_m", "link3_m", "base_height_m"):
        assert 0.0 < abs(getattr(geom, name) - getattr(kin.NOMINAL_KATANA, name)) < 0.0015
    zeros = inst.katana_zero_errors_deg()
    assert set(zeros) == set(kin.KATANA_MOTOR_NAMES) and max(abs(v) for v in zeros.values()) < 0.25
    assert inst.after_calibration(2).katana_zero_errors_deg() != zeros
    assert inst.after_calibration(1).katana_zero_errors_deg() == zeros  # the same run, the same zeros
    seat = inst.block_seat()
    assert 0.0 < np.linalg.norm(seat[:3, 3]) < 0.012
    assert not np.allclose(inst.regrasped(2).block_seat(), seat)
    np.testing.assert_allclose(inst.regrasped(1).block_seat(), seat, atol=1e-12)
    drift1, drift2 = inst.session_drift_deg(), inst.in_session(2).session_drift_deg()
    assert set(drift1) == {"neck_pitch", "neck_roll", "neck_yaw", "eyes_tilt", "eyes_version", "eyes_vergence"}
    assert all(0.1 <= abs(v) <= 0.3 for v in drift1.values())
    assert drift1 != drift2
    g1, g2 = inst.true_humanoid_geometry(), inst.in_session(2).true_humanoid_geometry()
    assert g1.joint_offsets_deg["neck_pitch"] - g2.joint_offsets_deg["neck_pitch"] == pytest.approx(
        drift1["neck_pitch"] - drift2["neck_pitch"])
    assert g1.joint_offsets_deg["torso_pitch"] == g2.joint_offsets_deg["torso_pitch"]  # absolute encoders


def test_a_version_1_file_still_loads_as_a_robot_without_the_new_errors():
    inst = RobotInstance.sample(5)
    d = inst.to_dict()
    for key in ("katana_link_errors_m", "variation_seed", "session", "placer_calibration", "grasp", "severity", "spec"):
        d.pop(key)
    d["version"] = 1
    old = RobotInstance.from_dict(d)
    assert old.joint_offsets_deg == inst.joint_offsets_deg and old.cameras == inst.cameras
    assert old.true_katana_geometry() == kin.NOMINAL_KATANA
    np.testing.assert_allclose(old.block_seat(), np.eye(4))
    assert old.session_drift_deg() == {}
