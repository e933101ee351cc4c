"""Robot instances: seeded, realistic in size, saved and loaded exactly, bad files refused clearly."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from drivers import kinematics as kin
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
        head = [abs(inst.joint_offsets_deg[n]) for n in ("neck_pitch", "neck_yaw", "eyes_tilt", "left_eye_pan")]
        assert all(0.8 <= v <= 2.0 for v in head)
        assert all(abs(inst.joint_offsets_deg[n]) <= 0.6 for n in kin.TORSO_JOINT_NAMES)
        errs = np.array(list(inst.link_errors_m.values()))
        assert len(errs) == 17 and np.all(np.abs(errs) <= 0.004) and 0.0005 < np.std(errs) < 0.004
        for eye, cam in inst.true_cameras().items():
            assert abs(cam.fx_px / kin.NOMINAL_CAMERA.fx_px - 1.0) < 0.06, eye
            assert 10.0 <= math.hypot(cam.cx_px - 320.0, cam.cy_px - 240.0) <= 45.0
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
        (lambda d: d.update(version=99), "field 'version' must be 1"),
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
