"""The hand marker: its detector on synthetic images (and that the block detector ignores it), and
in the rendered workcell: the cube on the simulated hand is found whole in both eyes, placed by a
localiser where the true hand carries it, and never taken for the block."""

from __future__ import annotations

import numpy as np
import pytest

from calibrationless.features import JOINT_NAMES, feature_vector
from calibrationless.geometry import GeometricLocaliser
from calibrationless.vision import DetectionStatus, MarkerConfig, MarkerDetector, RedBlockDetector
from controller.gaze import look_at
from controller.reach import ArmModel, solve_ik
from drivers import description as kin
from drivers.description.urdf import NOMINAL_HUMANOID_URDF
from sim_devices.instance import RobotInstance
from sim_devices.models.build import HAND_MARKER_RGBA, RED_BLOCK_RGBA
from sim_devices.render import StereoRenderer
from sim_devices.world import World


def _bgr(rgba: tuple[float, float, float, float], shade: float = 1.0) -> tuple[int, int, int]:
    r, g, b = (int(round(255 * shade * c)) for c in rgba[:3])
    return (b, g, r)


def _image(*squares: tuple[tuple[int, int, int], int, int, int]) -> np.ndarray:
    img = np.full((120, 160, 3), 150, dtype=np.uint8)
    for colour, x, y, size in squares:
        img[y : y + size, x : x + size] = colour
    return img


def test_marker_detector_finds_the_marker_colour_and_the_block_detector_does_not():
    green = _bgr(HAND_MARKER_RGBA, 0.8)
    red = _bgr(RED_BLOCK_RGBA)
    img = _image((green, 20, 30, 20), (red, 100, 60, 16))
    m = MarkerDetector().detect(img)
    assert m.status is DetectionStatus.FOUND
    assert m.cx_px == pytest.approx(29.5) and m.cy_px == pytest.approx(39.5)
    assert (m.x_px, m.y_px, m.w_px, m.h_px) == (20.0, 30.0, 20.0, 20.0)
    b = RedBlockDetector().detect(img)
    assert b.status is DetectionStatus.FOUND
    assert b.cx_px == pytest.approx(107.5) and b.cy_px == pytest.approx(67.5)
    # each alone: the other detector sees nothing
    assert RedBlockDetector().detect(_image((green, 20, 30, 20))).status is DetectionStatus.NOT_FOUND
    assert MarkerDetector().detect(_image((red, 100, 60, 16))).status is DetectionStatus.NOT_FOUND
    # the same layout as the block's detections, truncation included
    assert MarkerDetector().detect(_image((green, 0, 30, 20))).status is DetectionStatus.TRUNCATED


def test_marker_config_is_checked():
    with pytest.raises(ValueError, match="hue_min"):
        MarkerConfig(hue_min=90, hue_max=80)
    with pytest.raises(ValueError, match="sat_min"):
        MarkerConfig(sat_min=300)


def test_the_marker_is_part_of_the_nominal_hand_and_of_the_urdf():
    m = kin.NOMINAL_HAND_MARKER
    assert m.size_m == kin.NOMINAL_KATANA.block_size_m  # the block's size, for the block's localiser
    t = m.matrix()
    assert np.allclose(t[:3, :3].T @ t[:3, :3], np.eye(3))
    # on the palm side of the hand (the palm faces -y of the palm frame), resting on its surface
    assert m.centre_palm_m[1] == pytest.approx(-(0.015 + 0.5 * m.size_m))
    colour = f'rgba="{" ".join(repr(float(c)) for c in HAND_MARKER_RGBA)}"'
    assert colour in NOMINAL_HUMANOID_URDF.read_text(encoding="utf-8")
    with pytest.raises(kin.KinematicsError):
        kin.HandMarker.on_palm(along_m=-0.03)  # would stick out behind the hand


@pytest.fixture(scope="module")
def hand_in_view():
    """The instance-0 workcell with the hand reaching toward a point and both eyes on the marker."""
    instance = RobotInstance.sample(0)
    world = World(instance)
    renderer = StereoRenderer(world, renderer="tiny", noise_std=2.0, seed=3)
    base = dict(kin.HUMANOID_HOME_DEG)
    base.update({"torso_pitch": 15.0, "torso_roll": 0.0, "torso_yaw": 0.0})
    res = solve_ik((-0.36, -0.12, 0.10), base)
    assert res.converged
    pose = {**base, **res.as_dict()}
    true_arm = ArmModel(instance.true_humanoid_geometry())
    palm = true_arm.palm_pose(pose)
    marker = palm[:3, :3] @ np.asarray(kin.NOMINAL_HAND_MARKER.centre_palm_m) + palm[:3, 3]
    pose.update(look_at(marker, pose))
    world.set_humanoid_pose_deg(pose)
    world.place_block_root(np.array([-0.42, 0.10, 0.15]), check_workspace=False)  # out of the way
    pair = renderer.render_pair()
    yield instance, world, pose, marker, pair
    renderer.close()
    world.close()


def test_the_rendered_marker_is_found_and_placed_where_the_true_hand_carries_it(hand_in_view):
    instance, world, pose, marker, pair = hand_in_view
    det = MarkerDetector()
    ml, mr = det.detect(pair.left), det.detect(pair.right)
    assert ml.found and mr.found
    assert ml.area_px > 200 and mr.area_px > 200
    cams = world.true_cameras()
    oracle = GeometricLocaliser(world.true_humanoid, cams["left"], cams["right"])
    f = feature_vector(ml.box, mr.box, {n: pose[n] for n in JOINT_NAMES})
    p = np.asarray(oracle.predict_one(f)).reshape(3)
    # the silhouette of a cube seen obliquely is a few mm off its centre's projection
    assert np.linalg.norm(p - marker) < 0.006
    # and the nominal arm model puts the marker elsewhere (what the correction is for)
    nominal = ArmModel().palm_pose(pose)
    m_nom = nominal[:3, :3] @ np.asarray(kin.NOMINAL_HAND_MARKER.centre_palm_m) + nominal[:3, 3]
    assert np.linalg.norm(m_nom - marker) > 0.004


def test_the_block_detector_never_takes_the_marker_for_the_block(hand_in_view):
    *_, pair = hand_in_view
    red, green = RedBlockDetector(), MarkerDetector()
    for img in (pair.left, pair.right):
        overlap = np.count_nonzero(red.mask(img) & green.mask(img))
        assert overlap == 0
        assert np.count_nonzero(green.mask(img)) > 200
