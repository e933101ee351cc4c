"""The red-block detector on rendered images of the simulated workcell.

The claim "centroid within 0.5 px of the projected block centre" holds for a block seen face-on:
under perspective a cube seen obliquely shows its nearer faces larger, so its silhouette's
centroid drifts (by 1-3 px at the sampler's 0.25-0.4 m) from the projection of its 3-D centre.
The test therefore sets the block face-on: the placer holds it with its front face normal
pointing at the eye (the arm's vertical plane through the eye, gripper pitched up towards it),
and the eye (tilt, version) fixates its centre. Images are rendered without lens distortion,
with sensor noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibrationless.vision import DetectionStatus, RedBlockDetector
from drivers import description as kin
from drivers.description.gaze import eye_normalised, solve_joints
from sim_devices.instance import InstanceSpec, RobotInstance
from sim_devices.render import StereoRenderer
from sim_devices.world import World

# (torso pitch, neck pitch, eye-to-block distance m, elevation of the eye above the block deg),
# all within the placer's reach for the instance below.
FACE_ON_VIEWS = [
    (0.0, -10.0, 0.25, 30.0),
    (0.0, -20.0, 0.30, 20.0),
    (0.0, -10.0, 0.35, 20.0),
    (10.0, -20.0, 0.25, 30.0),
    (10.0, -30.0, 0.30, 20.0),
    (0.0, -30.0, 0.25, 40.0),
]


@pytest.fixture(scope="module")
def scene():
    # the block seated square in the gripper, so that the face-on views below are face on
    instance = RobotInstance.sample(5, InstanceSpec(seat_rot_sigma_deg=0.0))
    world = World(instance)
    renderer = StereoRenderer(world, renderer="tiny", distortion=False, noise_std=2.0, seed=1)
    yield instance, world, renderer
    renderer.close()
    world.close()


def _face_on(instance: RobotInstance, world: World, eye: str, view) -> np.ndarray:
    torso_pitch, neck_pitch, dist, elev = view
    geom = instance.true_humanoid_geometry()
    base = {"torso_pitch": torso_pitch, "neck_pitch": neck_pitch, "eyes_tilt": 0.0, "eyes_version": 0.0,
            "eyes_vergence": 0.0}
    e = kin.eye_pose(geom, base, eye)[:3, 3]
    b = instance.true_placer_base()[:3, 3]
    dxy = (b - e)[:2] / np.linalg.norm((b - e)[:2])
    h = dist * math.cos(math.radians(elev))
    p = np.array([e[0] + h * dxy[0], e[1] + h * dxy[1], e[2] - dist * math.sin(math.radians(elev))])
    world.place_block_root(p, gripper_pitch_deg=elev, check_workspace=False)
    block = world.true_block_position_root()
    k = 0 if eye == "left" else 2
    joints = solve_joints(base, ("eyes_tilt", "eyes_version"), lambda j: eye_normalised(geom, j, block)[k : k + 2])
    world.set_humanoid_pose_deg(joints)
    # the eye rotates about its optical centre, so it still lies on the block's face normal
    normal = world.true_block_pose_root()[:3, 2]
    axis = world.true_eye_pose_root(eye)[:3, 2]
    assert math.degrees(math.acos(min(1.0, abs(float(normal @ axis))))) < 1.5
    return block


@pytest.mark.parametrize("eye", ["left", "right"])
def test_centroid_within_half_pixel_of_projected_centre_face_on(scene, eye) -> None:
    instance, world, renderer = scene
    det = RedBlockDetector()
    errors = []
    for view in FACE_ON_VIEWS:
        block = _face_on(instance, world, eye, view)
        d = det.detect(renderer.render_eye(eye))
        assert d.status is DetectionStatus.FOUND
        uv = kin.project_root_points(renderer.cameras[eye], world.true_eye_pose_root(eye), block)[0]
        errors.append(math.hypot(d.cx_px - uv[0], d.cy_px - uv[1]))
        # the box holds the projected centre, about in its middle
        assert d.x_px < uv[0] < d.x_px + d.w_px and d.y_px < uv[1] < d.y_px + d.h_px
    assert max(errors) < 0.5, errors


def test_oblique_views_with_distortion_are_found_near_the_centre(scene) -> None:
    # What the sampler sees: poses that look roughly at the block, a distorting lens. The centroid
    # stays within several pixels of the (distorted) projection of the block's centre.
    instance, _, _ = scene
    from tools.sampling import PoseSampler, PoseSpec

    with World(instance) as world, StereoRenderer(world, renderer="tiny", noise_std=2.0, seed=2) as renderer:
        rng = np.random.default_rng(4)
        poses = PoseSampler(PoseSpec(fixation_jitter_m=0.01), rng)
        det = RedBlockDetector()
        for p in ((-0.40, -0.10, 0.05), (-0.30, 0.05, 0.15)):
            world.place_block_root(p)
            block = world.true_block_position_root()
            world.set_humanoid_pose_deg(poses.sample(block))
            pair = renderer.render_pair()
            for eye in ("left", "right"):
                d = det.detect(pair[eye])
                assert d.status is DetectionStatus.FOUND
                uv = kin.project_root_points(renderer.cameras[eye], world.true_eye_pose_root(eye), block)[0]
                assert math.hypot(d.cx_px - uv[0], d.cy_px - uv[1]) < 10.0
