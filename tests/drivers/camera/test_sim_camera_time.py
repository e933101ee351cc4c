"""Cameras in time: each frame exposed on the frame grid, delivered a transport latency later,
showing the scene of its exposure, stamped at exposure or receipt (and corrected by the driver)."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from drivers.base import ManualClock
from drivers.camera import StreamSettings, start_camera
from sim_devices.cameras import SimCamera


class RampScene:
    """A scene whose state is the time itself; ``showing`` pins it for the frame source."""

    def __init__(self, clock: ManualClock) -> None:
        self.clock = clock
        self.shown: float | None = None

    def state_at(self, t_s: float) -> float:
        return t_s

    @contextlib.contextmanager
    def showing(self, state: float):
        self.shown = state
        try:
            yield state
        finally:
            self.shown = None


def _source(scene: RampScene):
    def source(timestamp_s: float, width_px: int, height_px: int) -> np.ndarray:
        # the grey level encodes the scene time in ms (mod 256): what the image "shows"
        t = scene.shown if scene.shown is not None else scene.clock.now()
        img = np.zeros((height_px, width_px, 3), np.uint8)
        img[...] = int(round(t * 1000.0)) % 256
        return img

    return source


def _started(latency_s: float, stamp: str = "exposure", delay_s: float = 0.0):
    clock = ManualClock()
    scene = RampScene(clock)
    cam = SimCamera("cam", _source(scene), clock, latency_s=latency_s, timestamp=stamp, scene=scene)
    start_camera(cam, StreamSettings(640, 480, "BGR3", 30.0, 4))
    cam.timestamp_delay_s = delay_s
    return cam, clock


def test_a_frame_arrives_one_latency_after_its_exposure_and_shows_the_exposure():
    cam, clock = _started(0.04)
    f = cam.dequeue(1.0)
    t_exp = 1 / 30  # the first frame that ends after STREAMON at 0
    assert f.timestamp == pytest.approx(t_exp)
    assert clock.now() == pytest.approx(t_exp + 0.04)  # waited for the delivery, not the exposure
    clock.sleep(0.5)  # read much later: still the scene of the exposure
    assert int(f.image[0, 0, 0]) == round(t_exp * 1000) % 256


def test_receipt_stamps_and_the_driver_correction():
    cam, clock = _started(0.04, stamp="receipt")
    f = cam.dequeue(1.0)
    assert f.timestamp == pytest.approx(1 / 30 + 0.04)
    cam2, _ = _started(0.04, stamp="receipt", delay_s=0.04)
    g = cam2.dequeue(1.0)
    assert g.timestamp == pytest.approx(1 / 30)  # the profile's stated delay gives back the exposure


def test_latency_is_validated():
    with pytest.raises(ValueError, match="latency_s"):
        SimCamera("cam", lambda t, w, h: None, ManualClock(), latency_s=-0.01)
    with pytest.raises(ValueError, match="timestamp"):
        SimCamera("cam", lambda t, w, h: None, ManualClock(), timestamp="arrival")


def test_scene_history_interpolates_the_world_between_ticks():
    from sim_devices.render import SceneHistory
    from sim_devices.world import World

    with World(renderer="tiny") as world:
        hist = SceneHistory(world)
        t0 = world.clock.now()
        v0 = world.humanoid_joints_deg()["neck_yaw"]
        world.humanoid.set_joint_target_deg("neck_yaw", v0 + 20.0)
        world.clock.sleep(0.1)
        v1 = world.humanoid_joints_deg()["neck_yaw"]
        world.clock.sleep(0.1)
        v2 = world.humanoid_joints_deg()["neck_yaw"]
        assert v0 < v1 < v2  # moving
        assert hist.state_at(t0 + 0.1).humanoid_deg["neck_yaw"] == pytest.approx(v1)
        assert hist.state_at(t0 + 0.15).humanoid_deg["neck_yaw"] == pytest.approx(0.5 * (v1 + v2))
        assert hist.state_at(t0 + 0.5).humanoid_deg["neck_yaw"] == pytest.approx(v2)  # not yet: now
        with hist.showing(hist.state_at(t0)):
            assert world.render_pin is not None
        assert world.render_pin is None


def test_the_simulated_workcell_delivers_frames_late_with_exposure_stamps():
    from drivers.workcell import open_workcell

    with open_workcell("sim", sim_options={"camera_latency_s": 0.05}) as wc:
        t0 = wc.clock.now()
        pair = wc.stereo.read_pair(timeout_s=1.0, not_before_s=t0)
        assert pair.left.timestamp >= t0
        assert wc.clock.now() >= pair.left.timestamp + 0.05 - 1e-9
        assert wc.host.options.camera_timestamp == "exposure"


def test_a_pinned_past_state_is_what_the_renderer_draws():
    from sim_devices.render import SceneHistory, StereoRenderer
    from sim_devices.world import World

    with World(renderer="tiny") as world:
        world.place_block_root((-0.36, -0.08, 0.04))
        pose_a = {"neck_pitch": -25.0, "eyes_tilt": -18.0, "eyes_vergence": 12.0}
        world.set_humanoid_pose_deg(pose_a)
        hist = SceneHistory(world)
        world.clock.sleep(0.01)
        state_a = hist.state_at(world.clock.now())
        r = StereoRenderer(world, noise_std=0.0, distortion=False)
        img_a = r.render_eye("left")
        world.set_humanoid_pose_deg({**pose_a, "eyes_version": 8.0})
        img_b = r.render_eye("left")
        with hist.showing(state_a):
            img_pinned = r.render_eye("left")
        assert np.array_equal(img_pinned, img_a)
        assert not np.array_equal(img_b, img_a)
        assert np.array_equal(r.render_eye("left"), img_b)  # the pin is gone again
