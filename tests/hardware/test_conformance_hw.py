"""The conformance suites against the devices of ``--profile`` (real hardware, or a simulated profile).

    pytest tests/hardware --profile my-robot.toml                      # reads, identification, formats
    HW_ALLOW_MOTION=1 pytest tests/hardware --profile my-robot.toml    # and every test that moves

One class per interface, parametrised over the profile's devices: every ``[joints.*]`` bus
(``conformance_joints``), the ``[placer]`` (``conformance_placer``) and every ``[cameras.*]``
(``conformance_camera``). On hardware there is no ground truth: a joint's broadcast position is
checked against a polled encoder read, the arm against its own encoders, and the checks that need
to silence a bus or make the arm collide are skipped. Without ``--profile`` everything is skipped.
"""

from __future__ import annotations

import pytest
from conformance_camera import CameraBackend, CameraConformance
from conformance_joints import JointsConformance, JointsHarness
from conformance_placer import PlacerConformance, PlacerHarness
from hw_profile import profile_option

pytestmark = pytest.mark.hardware

# tests that never move anything on purpose (everything else waits for HW_ALLOW_MOTION=1 on hardware)
STILL = {
    "test_joint_names", "test_reads_every_joint_fresh_and_true", "test_readings_advance", "test_unknown_joint",
    "test_identify", "test_limits_cover_the_poses",
}


def pytest_generate_tests(metafunc):
    name = profile_option(metafunc.config)
    profile = None
    if name:
        from drivers.profile import ProfileError, load_profile

        try:
            profile = load_profile(name)
        except ProfileError:
            profile = None  # reported by the hw_profile fixture
    if "joint_section" in metafunc.fixturenames:
        parts = sorted(profile.joints) if profile else []
        metafunc.parametrize("joint_section", parts or [None], ids=parts or ["none"])
    if "camera_name" in metafunc.fixturenames:
        cams = sorted(profile.cameras) if profile else []
        metafunc.parametrize("camera_name", cams or [None], ids=cams or ["none"])


def _gate(request) -> None:
    if request.node.originalname not in STILL:
        request.getfixturevalue("motion_allowed")


def _fresh(device) -> None:
    """Hand the test a connected, inactive device, whatever the previous test left."""
    device.close()
    device.connect()


# ------------------------------------------------------------------ joints


def _joint_truth(wc, bus):
    if wc.host is not None:
        return wc.host.world.humanoid.joint_position_deg  # the simulated servos' encoder angles
    return lambda name: bus.read_encoder(name).value  # hardware: a polled encoder read


def _silencer(wc, part, bus):
    """(make_stale, restore) for a simulated bus; on hardware a bus cannot be silenced from here."""
    emu = wc.host.emulators.get(f"joints.{part}") if wc.host is not None else None
    if emu is None:
        def cannot(names):
            pytest.skip("cannot silence a real bus from the test")

        return cannot, lambda: None
    cfg = bus.config
    if hasattr(emu, "addresses"):  # CAN boards: silence whole boards (two joints each)
        def make_stale(names):
            addrs = {cfg.joints[n].address for n in names}
            for a in addrs:
                emu.set_silent(a, True)
            return [n for n, s in cfg.joints.items() if s.address in addrs]

        def restore():
            for a in emu.addresses:
                emu.set_silent(a, False)
    else:  # a Dynamixel chain: one servo each
        def make_stale(names):
            for n in names:
                emu.set_silent(cfg.joints[n].id, True)
            return list(names)

        def restore():
            for s in cfg.joints.values():
                emu.set_silent(s.id, False)
    return make_stale, restore


class TestJoints(JointsConformance):
    @pytest.fixture
    def joints_harness(self, request, joint_section, workcell):
        if joint_section is None:
            pytest.skip("the profile has no joint bus")
        _gate(request)
        bus = workcell.humanoid.buses[joint_section]
        _fresh(bus)
        make_stale, restore = _silencer(workcell, joint_section, bus)
        limits = {n: (workcell.limits[n].min_deg, workcell.limits[n].max_deg, workcell.limits[n].max_speed_deg_s)
                  for n in bus.joint_names}
        kind = type(bus).__name__
        tol = 0.09 if kind == "DynamixelJoints" else 0.05  # one servo pulse / a few CAN encoder ticks
        yield JointsHarness(device=bus, clock=workcell.clock, true_position_deg=_joint_truth(workcell, bus),
                            limits=limits, make_stale=make_stale, restore=restore,
                            stale_after_s=bus.config.stale_after_s, tolerance_deg=tol if workcell.host else 0.2)
        restore()
        bus.close()


# ------------------------------------------------------------------ the placer


def _poses(spread_deg: float) -> list[dict[str, float]]:
    from drivers.katana.units import KATANA_450_MOTORS

    park = {m.name: m.enc_to_deg(m.enc_after_calibration) for m in KATANA_450_MOTORS}
    a = {n: park[n] + spread_deg for n in ("katana_m1", "katana_m3", "katana_m4", "katana_m5")}
    a["katana_m2"] = park["katana_m2"] - spread_deg
    b = {n: v + (spread_deg if n != "katana_m2" else -spread_deg) for n, v in a.items()}
    return [a, b]


class TestPlacer(PlacerConformance):
    @pytest.fixture
    def placer_harness(self, request, workcell):
        arm = workcell.placer
        if arm is None:
            pytest.skip("the profile has no [placer]")
        _gate(request)
        _fresh(arm)
        saved_limits = arm.motor_limits_deg()  # a test narrows them; the next one gets the profile's back
        sim = workcell.host
        if sim is not None:
            fw = sim.emulators["placer"]
            world = sim.world
            harness = PlacerHarness(
                arm=arm, clock=workcell.clock, poses=_poses(20.0), calibrated=arm.calibrated,
                true_motors_deg=lambda: {n: world.placer.joint_position_deg(n) for n in arm.motor_names[:5]},
                trigger_crash=fw.inject_crash, move_timeout_s=30.0,
            )
        else:
            harness = PlacerHarness(arm=arm, clock=workcell.clock, poses=_poses(5.0), calibrated=arm.calibrated,
                                    move_timeout_s=30.0)
        yield harness
        for name, (lo, hi) in saved_limits.items():
            arm.set_limits(name, lo, hi)
        arm.close()


# ------------------------------------------------------------------ cameras


class TestCameras(CameraConformance):
    @pytest.fixture
    def backend(self, camera_name, workcell):
        if camera_name is None:
            pytest.skip("the profile has no camera")
        cam = workcell.cameras[camera_name]
        cam.close()
        cfg = workcell.profile.device_config(f"cameras.{camera_name}",
                                             workcell.host.endpoints if workcell.host is not None else None)
        return CameraBackend(cam, workcell.clock, cfg.width_px, cfg.height_px, cfg.pixelformat, cfg.fps)
