"""The workcell from a profile: connected devices, the simulated-host hook, and one hardware-in-the-loop run.

The HIL test drives the production drivers against the emulators over their real transports: a
head joint through CAN frames on the virtual bus, the Katana through its serial protocol on a pty,
and a stereo pair grabbed through the V4L2-style camera interface, in which the red block the
Katana holds must be visible where the nominal model says it is.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from drivers import description as kin
from drivers.base import DeviceError, DeviceState, LimitError, ManualClock
from drivers.camera import StereoCamera
from drivers.camera.virtual import register_node, unregister_node
from drivers.profile import ProfileError, load_profile, parse_profile
from drivers.workcell import HumanoidJoints, Workcell, open_workcell

ROOT = Path(__file__).resolve().parents[2]


def red_blob(img: np.ndarray) -> tuple[int, float, float]:
    """Pixel count and centroid (x, y) of the saturated red block."""
    b, g, r = (img[..., i].astype(int) for i in range(3))
    ys, xs = np.nonzero((r > 120) & (g < 70) & (b < 70))
    if not len(xs):
        return 0, float("nan"), float("nan")
    return len(xs), float(xs.mean()), float(ys.mean())


@pytest.fixture(scope="module")
def sim():
    wc = open_workcell("sim", sim_options={"renderer": "tiny"})
    try:
        yield wc
    finally:
        wc.close()


def test_open_workcell_gives_connected_devices(sim: Workcell):
    from drivers.can_joints import JointBus
    from drivers.katana import KatanaArm

    assert sim.is_connected
    assert set(sim.humanoid.buses) == {"head", "torso", "left_arm"}
    assert all(isinstance(b, JointBus) and b.is_connected for b in sim.humanoid.buses.values())
    assert isinstance(sim.placer, KatanaArm) and sim.placer.is_connected
    assert isinstance(sim.stereo, StereoCamera)
    assert sim.stereo.left.streaming and sim.stereo.right.streaming
    assert set(sim.devices()) == {
        "joints.head", "joints.torso", "joints.left_arm", "placer", "cameras.left", "cameras.right"
    }
    assert sim.granted_formats["left"].width_px == 640
    assert len(sim.joints.joint_names) == 16
    assert set(sim.limits) >= set(sim.joints.joint_names)
    assert np.allclose(sim.root_T_placer_base, kin.NOMINAL_LAYOUT.root_T_katana_base())
    assert sim.model == "icub-v2"
    assert sim.clock is sim.host.clock
    # every driver runs on the world's clock
    assert all(getattr(d, "clock", sim.clock) is sim.clock for d in sim.devices().values())


def test_hardware_in_the_loop_can_katana_and_stereo(sim: Workcell):
    sim.activate()
    # the placer holds the block at a reference point in front of the humanoid (nominal IK)
    p_root = np.array([-0.40, -0.04, 0.02])
    base_T_root = kin.invert_transform(sim.root_T_placer_base)
    motors = kin.katana_ik(kin.NOMINAL_KATANA, base_T_root[:3, :3] @ p_root + base_T_root[:3, 3])
    sim.placer.move_to(motors)
    # the head looks down at it, over CAN
    frames_before = sim.humanoid.buses["head"].stats["frames_received"]
    sim.joints.move_to({"neck_pitch": -20.0, "eyes_tilt": -15.0, "eyes_vergence": 10.0})
    sim.joints.wait_until_done(timeout_s=10.0)
    arrived = sim.placer.wait_arrived(timeout_s=30.0)
    for m, deg in motors.items():
        assert arrived.value[m] == pytest.approx(deg, abs=0.1)
    joints = sim.joints.positions()
    assert joints["neck_pitch"].value == pytest.approx(-20.0, abs=0.05)
    assert sim.clock.now() - joints["neck_pitch"].timestamp < 0.05
    assert sim.humanoid.buses["head"].stats["frames_received"] > frames_before
    # and the true world followed: encoder angles on the plant, block where the true placer put it
    truth = sim.host.ground_truth
    assert truth.humanoid_joints_deg()["neck_pitch"] == pytest.approx(-20.0, abs=0.05)
    assert np.linalg.norm(truth.block_position_root() - p_root) < 0.03  # nominal vs true base pose

    t_settled = sim.clock.now()
    renders = [sim.host.emulators[f"cameras.{e}"].counters.renders for e in ("left", "right")]
    pair = sim.stereo.read_pair(timeout_s=1.0, not_before_s=t_settled)
    assert pair.left.timestamp >= t_settled and abs(pair.skew_s) <= sim.profile.stereo.max_skew_s
    after = [sim.host.emulators[f"cameras.{e}"].counters.renders for e in ("left", "right")]
    assert [a - b for a, b in zip(after, renders, strict=True)] == [1, 1]  # one render per eye
    jd = {k: r.value for k, r in joints.items()}
    for eye, img in zip(("left", "right"), pair.images, strict=True):
        n, cx, cy = red_blob(img)
        assert n > 300, f"block not visible in the {eye} image"
        uv = kin.project_root_points(kin.NOMINAL_CAMERA, kin.eye_pose(kin.NOMINAL_HUMANOID, jd, eye), p_root)[0]
        assert abs(cx - uv[0]) < 60 and abs(cy - uv[1]) < 60, (eye, cx, cy, uv)


def test_moves_outside_the_profile_limits_are_refused_before_anything_moves(sim: Workcell):
    sim.activate()
    before = sim.joints.positions()["torso_yaw"].value
    with pytest.raises(LimitError, match="neck_pitch"):
        sim.joints.move_to({"torso_yaw": before + 5.0, "neck_pitch": 25.0})  # 25 > 22: the whole move is refused
    with pytest.raises(LimitError, match="speed"):
        sim.joints.move_to({"neck_yaw": 5.0}, speeds_deg_s=500.0)
    sim.clock.sleep(0.2)
    assert sim.joints.positions()["torso_yaw"].value == pytest.approx(before, abs=0.01)
    with pytest.raises(KeyError, match="r_elbow"):
        sim.joints.bus_for("r_elbow")


def test_faults_set_in_the_profile_reach_every_emulator_and_the_drivers_notice():
    faults = {"cameras": {"drop_rate": 0.3}, "can": {"frame_loss": 0.05}, "katana": {"corrupt_byte_rate": 0.01}}
    wc = open_workcell("sim", sim_options={"renderer": "tiny", "faults": faults})
    try:
        for _ in range(20):
            wc.stereo.release(wc.stereo.grab_pair(timeout_s=1.0, latest=False))
        for _ in range(40):
            wc.placer.read_positions_enc()  # raw encoders: readable before calibration
            wc.clock.sleep(0.01)
            wc.joints.positions()
        counts = wc.host.fault_counts()
        assert counts["cameras.left"]["dropped_fault"] > 0
        report = wc.stereo.report()
        assert report["left"]["sequence_gaps"] >= counts["cameras.left"]["dropped_fault"] - 1
        assert wc.stereo.stats.max_abs_skew_s <= wc.profile.stereo.max_skew_s
        assert counts["joints.head"]["frames_lost"] > 0
        assert counts["placer"]["corrupted_bytes"] > 0
        assert wc.placer.stats.retries > 0  # the driver saw the corruption and asked again
    finally:
        wc.close()
    assert all(d.state is DeviceState.DISCONNECTED for d in wc.devices().values())


def test_sim_dxl_moves_the_head_on_dynamixel(monkeypatch):
    import dynamixel_sdk.port_handler as port_handler

    from drivers.dynamixel import DynamixelJoints

    # the SDK's ~34 ms packet timeout is shorter than the scheduling pauses of a loaded 2-core machine;
    # this test checks behaviour, not latency
    monkeypatch.setattr(port_handler, "LATENCY_TIMER", 50)

    wc = open_workcell("sim-dxl", sim_options={"renderer": "tiny", "katana_calibrated": True})
    try:
        head = wc.humanoid.buses["head"]
        assert isinstance(head, DynamixelJoints)
        for bus in wc.humanoid.buses.values():
            bus.activate()
        wc.joints.move_to({"neck_yaw": 20.0, "torso_yaw": -5.0})
        wc.joints.wait_until_done(timeout_s=5.0)
        assert wc.joints.position("neck_yaw").value == pytest.approx(20.0, abs=0.1)
        assert wc.joints.position("torso_yaw").value == pytest.approx(-5.0, abs=0.05)
        assert wc.host.ground_truth.humanoid_joints_deg()["neck_yaw"] == pytest.approx(20.0, abs=0.1)
    finally:
        wc.close()


# ---- the simulated-host hook, without a world ---------------------------------------------------
class FakeHost:
    """A host entry point for tests: publishes two synthetic cameras."""

    def __init__(self, options):
        from sim_devices.cameras import SimCamera, checkerboard_source

        self.clock = ManualClock()
        self.options = options
        self.cams = {e: SimCamera(e, checkerboard_source(), self.clock, phase_s=0.001 * i)
                     for i, e in enumerate(("left", "right"))}
        self.endpoints = {}
        for eye, cam in self.cams.items():
            node = f"fake-host-{id(self)}-{eye}"
            register_node(node, cam)
            self.endpoints[f"camera_{eye}"] = node
        self.closed = False

    def close(self):
        for node in self.endpoints.values():
            unregister_node(node)
        self.closed = True


def fake_host(profile, options):
    return FakeHost(options)


CAMERAS_ONLY = textwrap.dedent(
    """
    [sim]
    host = "test_workcell:fake_host"
    colour = "blue"
    [cameras.left]
    type = "virtual"
    node = "${sim.camera_left}"
    width_px = 320
    height_px = 240
    [cameras.right]
    type = "virtual"
    node = "${sim.camera_right}"
    width_px = 333
    height_px = 250
    pixelformat = "YUYV"
    [stereo]
    max_skew_s = 0.002
    """
)


def test_the_host_hook_is_resolved_by_name_and_its_endpoints_used():
    p = parse_profile(CAMERAS_ONLY, path=Path("cams.toml"))
    with open_workcell(p, sim_options={"colour": "red"}) as wc:
        assert isinstance(wc.host, FakeHost) and wc.host.options["colour"] == "red"
        assert wc.clock is wc.host.clock
        assert wc.stereo.left is wc.host.cams["left"]
        # the right camera adjusted the request to what it supports
        assert (wc.granted_formats["right"].width_px, wc.granted_formats["right"].pixelformat) == (320, "BGR3")
        pair = wc.stereo.read_pair(timeout_s=1.0)
        assert pair.skew_s == pytest.approx(0.001) and pair.left.image.shape == (240, 320, 3)
        host = wc.host
    assert host.closed and not host.cams["left"].is_connected


def test_a_bad_host_entry_point_is_one_clear_error():
    p = parse_profile(CAMERAS_ONLY.replace("test_workcell:fake_host", "no_such_module:start"), path=Path("c.toml"))
    with pytest.raises(ProfileError, match=r"profile c.toml: \[sim\] host: cannot load 'no_such_module:start'"):
        open_workcell(p)


STARTED_HOSTS: list[FakeHost] = []


def remembered_host(profile, options):
    host = FakeHost(options)
    STARTED_HOSTS.append(host)
    return host


def test_a_failing_device_closes_everything_opened_before():
    STARTED_HOSTS.clear()
    text = CAMERAS_ONLY.replace("fake_host", "remembered_host")
    text = text.replace('node = "${sim.camera_right}"', 'node = "absent"')
    p = parse_profile(text, path=Path("c.toml"))
    with pytest.raises(DeviceError, match="no video node 'absent'"):
        open_workcell(p)
    assert len(STARTED_HOSTS) == 1 and STARTED_HOSTS[0].closed
    assert not STARTED_HOSTS[0].cams["left"].is_connected


def test_open_workcell_refuses_a_clock_for_a_simulated_profile():
    with pytest.raises(ValueError, match="host's clock"):
        open_workcell(parse_profile(CAMERAS_ONLY, path=Path("c.toml")), clock=ManualClock())


def test_hardware_profile_without_the_hardware_fails_cleanly():
    with pytest.raises(DeviceError):
        open_workcell("hardware-example")


def test_unknown_profile():
    with pytest.raises(ProfileError, match="unknown profile 'nowhere'"):
        open_workcell("nowhere")


def test_humanoid_joints_split_moves_per_bus():
    class Bus:
        def __init__(self, names):
            self.joint_names = tuple(names)
            self.moves = []

        def move_to(self, targets, speeds=None):
            self.moves.append((dict(targets), speeds))

        def motion_done(self, names):
            return True

    head, torso = Bus(["neck_pitch"]), Bus(["torso_yaw"])
    limits = load_profile("sim").limits
    hj = HumanoidJoints({"head": head, "torso": torso}, limits, ManualClock())
    hj.move_to({"neck_pitch": -5.0, "torso_yaw": 3.0}, speeds_deg_s={"neck_pitch": 10.0})
    assert head.moves == [({"neck_pitch": -5.0}, {"neck_pitch": 10.0})]
    assert torso.moves == [({"torso_yaw": 3.0}, None)]
    hj.wait_until_done()


def test_drivers_never_import_the_simulation():
    code = textwrap.dedent(
        """
        import sys
        from drivers.profile import load_profile
        from drivers.workcell import build_workcell
        for name in ("sim", "sim-dxl", "hardware-example"):
            p = load_profile(name)
            for s in p.sections():
                s.config({k: "x" for _, k in s.placeholders()})
        bad = sorted(m for m in sys.modules if m.startswith("sim_devices"))
        assert not bad, bad
        """
    )
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)
    for path in (ROOT / "drivers").rglob("*.py"):
        text = path.read_text()
        assert "import sim_devices" not in text and "from sim_devices" not in text, path
