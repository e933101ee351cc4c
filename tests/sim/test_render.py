"""Stereo rendering: the red block appears where the true cameras project it."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from drivers import description as kin
from sim_devices.instance import RobotInstance
from sim_devices.render import RenderError, StereoRenderer, measure_render_pair_ms, opengl_projection, plan_canvas
from sim_devices.world import World

POSE = {"neck_pitch": -25.0, "eyes_tilt": -18.0, "eyes_vergence": 12.0}
BLOCK = (-0.36, -0.08, 0.04)


def red_centroid(img_bgr: np.ndarray) -> tuple[float, float, int]:
    b, g, r = (img_bgr[..., i].astype(int) for i in range(3))
    mask = (r > 90) & (r > 2.5 * g) & (r > 2.5 * b)
    vs, us = np.nonzero(mask)
    return float(us.mean()), float(vs.mean()), int(mask.sum())


def block_centre_px(world: World, cam: kin.CameraIntrinsics, eye: str) -> np.ndarray:
    return kin.project_root_points(cam, world.true_eye_pose_root(eye), world.true_block_position_root())[0]


@pytest.fixture(scope="module")
def world():
    w = World(RobotInstance.sample(4))
    w.place_block_root(BLOCK)
    w.set_humanoid_pose_deg(POSE)
    yield w
    w.close()


def test_projection_matrix_maps_the_principal_point_to_the_centre_of_the_pixel():
    m = np.array(opengl_projection(400.0, 410.0, 300.0, 200.0, 640, 480)).reshape(4, 4).T
    # a point on the optical axis (OpenGL camera looks down -z) lands at pixel (cx, cy)
    clip = m @ np.array([0.0, 0.0, -1.0, 1.0])
    ndc = clip[:3] / clip[3]
    u = (ndc[0] + 1) / 2 * 640 - 0.5
    v = (1 - ndc[1]) / 2 * 480 - 0.5
    assert u == pytest.approx(300.0) and v == pytest.approx(200.0)


def hide_gripper(world: World) -> None:
    link = world._link_index[world.body_placer]["katana_gripper"]
    world.client.changeVisualShape(world.body_placer, link, rgbaColor=[0, 0, 0, 0])


def test_undistorted_render_puts_the_block_where_the_true_pinhole_predicts():
    with World(RobotInstance.sample(4)) as world:
        world.place_block_root(BLOCK)
        world.set_humanoid_pose_deg(POSE)
        hide_gripper(world)  # nothing may occlude the block for a sharp check
        r = StereoRenderer(world, distortion=False, noise_std=0.0)
        pair = r.render_pair()
        check_undistorted(world, r, pair)


def check_undistorted(world, r, pair):
    assert pair.renderer == "tiny" == world.renderer
    for eye in ("left", "right"):
        img = pair[eye]
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
        u, v, n = red_centroid(img)
        assert n > 300
        expected = block_centre_px(world, r.cameras[eye], eye)
        # a rough check: the silhouette centroid of a cube seen obliquely is not exactly the
        # projection of its centre (perspective); the exact check is the square test below
        assert np.hypot(u - expected[0], v - expected[1]) < 2.0, (eye, u, v, expected)


def test_distorted_render_follows_the_lens_model(world):
    r = StereoRenderer(world, distortion=True, noise_std=0.0)
    world.set_humanoid_pose_deg({**POSE, "eyes_version": 22.0, "eyes_tilt": -8.0})  # block near a corner
    for eye in ("left", "right"):
        cam = r.cameras[eye]
        assert cam.has_distortion
        img = r.render_eye(eye)
        u, v, n = red_centroid(img)
        expected = block_centre_px(world, cam, eye)
        pinhole = block_centre_px(world, cam.without_distortion(), eye)
        assert np.hypot(u - expected[0], v - expected[1]) < 2.5, (eye, u, v, expected)
        assert np.hypot(pinhole[0] - expected[0], pinhole[1] - expected[1]) > 15.0  # the lens matters here
        # barrel distortion: no undrawn (black) border, the canvas covered every output pixel
        for corner in (img[0, 0], img[0, -1], img[-1, 0], img[-1, -1]):
            assert corner.sum() > 0
        canvas = r.canvases[eye]
        assert canvas.width_px >= 640 and canvas.height_px >= 480 and 0.85 < canvas.scale <= 1.0
    world.set_humanoid_pose_deg(POSE)


def test_noise_is_seeded_and_light(world):
    a = StereoRenderer(world, noise_std=2.0, seed=5)
    b = StereoRenderer(world, noise_std=2.0, seed=5)
    clean = StereoRenderer(world, noise_std=0.0)
    ia, ib, ic = a.render_eye("left"), b.render_eye("left"), clean.render_eye("left")
    np.testing.assert_array_equal(ia, ib)
    diff = ia.astype(int) - ic.astype(int)
    assert 1.0 < diff.std() < 3.0
    assert a.render_eye("left").tolist() != ia.tolist()  # a new frame draws new noise


def test_canvas_without_distortion_is_the_camera():
    cam = kin.CameraIntrinsics(450.0, 451.0, 330.0, 230.0)
    c = plan_canvas(cam)
    assert (c.width_px, c.height_px, c.fx_px, c.cx_px, c.scale) == (640, 480, 450.0, 330.0, 1.0)


def egl_or_skip() -> World:
    try:
        return World(RobotInstance.sample(4), renderer="egl")
    except RenderError as e:
        pytest.skip(f"EGL renderer not available: {e}")


@pytest.mark.parametrize("renderer", ["tiny", "egl"])
def test_fronto_parallel_square_lands_on_the_predicted_pixel(renderer):
    """A flat square facing the camera projects to a square whose centroid is the projection of its
    centre: the renderer, the projection matrix and the pixel convention agree within 0.5 px."""
    w = World(RobotInstance.sample(4)) if renderer == "tiny" else egl_or_skip()
    with w:
        w.set_humanoid_pose_deg({"neck_pitch": -25.0})
        r = StereoRenderer(w, distortion=False, noise_std=0.0)
        assert r.renderer == renderer
        shape = w.client.createVisualShape(p.GEOM_BOX, halfExtents=[0.01, 0.01, 0.0005], rgbaColor=[1, 0, 0, 1])
        root_T_world = kin.invert_transform(w.world_T_root)
        for eye in ("left", "right"):
            root_T_eye = w.true_eye_pose_root(eye)
            world_T_eye = w.world_T_root @ root_T_eye
            for dx, dy in ((0.0, 0.0), (0.0811, -0.0523), (-0.05, 0.031)):
                c = world_T_eye[:3, 3] + 0.3 * world_T_eye[:3, 2] + dx * world_T_eye[:3, 0] + dy * world_T_eye[:3, 1]
                orn = p.getQuaternionFromEuler(kin.matrix_to_rpy(world_T_eye))
                body = w.client.createMultiBody(0, -1, shape, c.tolist(), orn)
                u, v, n = red_centroid(r.render_eye(eye))
                w.client.removeBody(body)
                c_root = root_T_world[:3, :3] @ c + root_T_world[:3, 3]
                expected = kin.project_root_points(r.cameras[eye], root_T_eye, c_root)[0]
                side_px = 0.02 * r.cameras[eye].fx_px / 0.3  # the square's side at 0.3 m
                assert n > 0.8 * side_px**2
                assert abs(u - expected[0]) < 0.5 and abs(v - expected[1]) < 0.5, (eye, u, v, expected)


def test_parallel_rendering_gives_the_same_pair(world):
    seq = StereoRenderer(world, noise_std=2.0, seed=3)
    with StereoRenderer(world, noise_std=2.0, seed=3, parallel=True) as par:
        a, b = seq.render_pair(), par.render_pair()
        np.testing.assert_array_equal(a.left, b.left)
        np.testing.assert_array_equal(a.right, b.right)
        # the worker follows the world's joints
        world.set_humanoid_pose_deg({**POSE, "neck_yaw": 10.0})
        np.testing.assert_array_equal(seq.render_pair().right, par.render_pair().right)
    world.set_humanoid_pose_deg(POSE)


def test_renderer_can_be_switched_and_is_recorded():
    with World(RobotInstance.sample(4)) as w:
        assert w.renderer == "tiny"
        try:
            r = StereoRenderer(w, renderer="egl", noise_std=0.0)
        except RenderError as e:
            pytest.skip(f"EGL renderer not available: {e}")
        assert r.renderer == w.renderer == "egl"
        w.place_block_root(BLOCK)
        w.set_humanoid_pose_deg(POSE)
        u, v, n = red_centroid(r.render_eye("left"))
        expected = block_centre_px(w, r.cameras["left"], "left")
        assert n > 300 and np.hypot(u - expected[0], v - expected[1]) < 3.0


def test_measure_render_pair_ms_reports_the_renderer():
    d = measure_render_pair_ms("tiny", n=2, warmup=0)
    assert d["renderer"] == "tiny" and d["parallel"] is False and d["n"] == 2
    assert 0 < d["min_ms"] <= d["median_ms"] <= d["p90_ms"] and d["cpu_ms"] > 0
    assert d["canvas"][0] >= 640 and d["canvas"][1] >= 480
