"""JointBus against the emulated boards: config, limits, polling, faults noticed and recovered, lockstep."""

from __future__ import annotations

import tomllib

import can
import pytest
from can_rig import TEST_JOINTS, make_rig, new_channel

from drivers.base import (
    DeviceError,
    DeviceFault,
    DeviceState,
    DeviceTimeout,
    LimitError,
    ManualClock,
    NotConnectedError,
)
from drivers.can_joints import (
    CanJointsConfig,
    ConfigError,
    ControlMode,
    JointBus,
    JointSpec,
    StaleReadingError,
)
from drivers.can_joints.codec import Command, PollingRequest, encode
from drivers.profiles.icub_can import head_torso_config
from sim_devices.can_faults import CanFaultConfig, FaultConfigError


@pytest.fixture
def rig():
    r = make_rig()
    yield r
    r.close()


# ------------------------------------------------------------------ configuration

TOML = """
[humanoid.joints]
type = "can_joints"
interface = "virtual"
channel = "sim-can0"
stale_after_s = 0.08
encoder_ticks_per_deg = 11.375
[humanoid.joints.bus_kwargs]
receive_own_messages = false
[humanoid.joints.joints.neck_pitch]
address = 1
axis = 0
min_deg = -30
max_deg = 22.0
max_speed_deg_s = 100
[humanoid.joints.joints.neck_roll]
address = 1
axis = 1
min_deg = -20.0
max_deg = 20.0
max_speed_deg_s = 100.0
encoder_ticks_per_deg = -182.044
zero_deg = 1.5
"""


def test_config_from_toml():
    table = tomllib.loads(TOML)["humanoid"]["joints"]
    cfg = CanJointsConfig.from_dict(table, where="sim.toml: [humanoid.joints]")
    assert cfg.joint_names == ("neck_pitch", "neck_roll")
    assert cfg.stale_after_s == 0.08
    assert cfg.joints["neck_pitch"] == JointSpec(1, 0, -30.0, 22.0, 100.0, 11.375, 0.0)
    assert cfg.joints["neck_roll"].encoder_ticks_per_deg == -182.044
    assert cfg.joints["neck_roll"].zero_deg == 1.5
    assert cfg.bus_kwargs == {"receive_own_messages": False}
    assert cfg.addresses == (1,)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t["joints"]["neck_roll"].update(axis=2), "[humanoid.joints].joints.neck_roll.axis: must be 0 or 1"),
        (lambda t: t["joints"]["neck_roll"].update(axis=0), "joints.neck_roll: address 1 axis 0 is already joint"),
        (lambda t: t.update(host_address=1), "joints.neck_pitch.address: 1 is the host's own address"),
        (lambda t: t["joints"]["neck_roll"].update(address=16), "joints.neck_roll.address: must be a board address"),
        (lambda t: t["joints"]["neck_roll"].update(min_deg=30.0), "joints.neck_roll.max_deg: must exceed min_deg"),
        (lambda t: t["joints"]["neck_roll"].update(max_speed_deg_s=0), "max_speed_deg_s: must be positive"),
        (lambda t: t["joints"]["neck_roll"].update(max_deg="20"), "joints.neck_roll.max_deg: must be a finite number"),
        (lambda t: t["joints"]["neck_roll"].update(spin=1), "joints.neck_roll.spin: unknown field"),
        (lambda t: t["joints"]["neck_roll"].pop("axis"), "joints.neck_roll.axis: is required"),
        (lambda t: t.update(limit_policy="ignore"), "limit_policy: must be one of refuse, clamp"),
        (lambda t: t.update(stale_after_s=-1), "stale_after_s: must be a positive number"),
        (lambda t: t.update(bitrate=1e6), "bitrate: must be an integer"),
        (lambda t: t.update(receive="magic"), "receive: must be one of"),
        (lambda t: t.update(channell="x"), "channell: unknown field"),
        (lambda t: t.update(type="dynamixel"), "type: must be 'can_joints'"),
        (lambda t: t.update(broadcast_mask=0x04), "broadcast_mask: must enable the POSITION broadcast"),
        (lambda t: t.update(joints={}), "joints: must be a table of joints"),
        (lambda t: t["joints"]["neck_roll"].update(max_speed_deg_s=1e9), "joints.neck_roll: limits do not fit"),
    ],
)
def test_config_errors_name_the_field(edit, message):
    table = tomllib.loads(TOML)["humanoid"]["joints"]
    edit(table)
    with pytest.raises(ConfigError) as info:
        CanJointsConfig.from_dict(table, where="sim.toml: [humanoid.joints]")
    assert message in str(info.value)
    assert str(info.value).startswith("sim.toml: [humanoid.joints].")
    assert "\n" not in str(info.value)


def test_head_torso_config():
    limits = {n: (-10.0, 10.0) for n in ("neck_pitch neck_roll neck_yaw eyes_tilt eyes_version eyes_vergence "
                                        "torso_yaw torso_roll torso_pitch").split()}
    cfg = head_torso_config(limits, dict.fromkeys(limits, 50.0), channel="x")
    assert len(cfg.joints) == 9
    assert cfg.addresses == (1, 2, 3, 4, 5)
    assert cfg.joints["eyes_vergence"].address == 3 and cfg.joints["eyes_vergence"].axis == 1


def test_unknown_interface_is_a_clear_error():
    cfg = CanJointsConfig(joints=TEST_JOINTS, interface="no-such-interface", channel="x")
    with pytest.raises(DeviceError) as info:
        JointBus(cfg, ManualClock()).connect()
    assert "no-such-interface" in str(info.value)


def test_connect_times_out_naming_the_silent_joints():
    clock = ManualClock()
    bus = JointBus(CanJointsConfig(joints=TEST_JOINTS, channel=new_channel(), connect_timeout_s=0.2), clock)
    with pytest.raises(DeviceTimeout) as info:
        bus.connect()
    assert "neck_pitch (address 1)" in str(info.value) and "neck_yaw (address 2)" in str(info.value)
    assert bus.state is DeviceState.DISCONNECTED
    assert clock.now() == pytest.approx(0.2, abs=0.01)  # waited through the clock only


# ------------------------------------------------------------------ reading and commanding


def test_connect_enables_broadcasts_and_limits(rig):
    for name, spec in TEST_JOINTS.items():
        ax = rig.emu._boards[spec.address].axes[spec.axis]
        lo, hi = sorted((spec.scale.deg_to_ticks(spec.min_deg), spec.scale.deg_to_ticks(spec.max_deg)))
        assert (ax.min_ticks, ax.max_ticks) == (lo, hi), name
        assert ax.mode == ControlMode.IDLE
    rig.bus.activate()
    assert all(rig.bus.control_mode(n) is ControlMode.POSITION for n in TEST_JOINTS)


def test_broadcast_rate_is_200_hz_per_address(rig):
    seen = []
    rig.bus.add_listener(lambda name, r: seen.append((name, r.timestamp)))
    rig.clock.advance(0.0)
    t0 = rig.clock.now()
    while rig.clock.now() < t0 + 1.0 - 1e-9:
        rig.clock.sleep(0.001)
    per_joint = {n: sum(1 for m, _ in seen if m == n) for n in TEST_JOINTS}
    assert all(199 <= c <= 201 for c in per_joint.values()), per_joint


def test_positions_follow_the_plant_with_offsets_and_flipped_encoders(rig):
    rig.bank.set_joint_position_deg("neck_roll", 12.34)
    rig.bank.set_joint_position_deg("neck_yaw", -33.0)
    rig.clock.sleep(0.006)
    assert rig.bus.position("neck_roll").value == pytest.approx(12.34, abs=0.5 / 182.044)
    assert rig.bus.position("neck_yaw").value == pytest.approx(-33.0, abs=0.5 / 11.375)
    assert rig.bus.read_encoder("neck_roll").value == pytest.approx(12.34, abs=0.5 / 182.044)


def test_clamp_policy_moves_to_the_limit():
    r = make_rig(limit_policy="clamp")
    try:
        r.bus.activate()
        r.bus.move_to({"neck_pitch": 80.0}, 1000.0)
        assert r.bus.stats["clamped"] == 2
        assert r.bus.wait_until_done(timeout_s=3.0)
        assert r.bank.joint_position_deg("neck_pitch") == pytest.approx(22.0, abs=0.01)
        # the board was asked for 100 deg/s at most: the move took at least 17 deg / 100 deg/s
        assert r.clock.now() > 0.17
    finally:
        r.close()


def test_board_limits_clamp_even_if_the_host_did_not_check(rig):
    rig.bus.activate()
    spec = TEST_JOINTS["neck_pitch"]
    rig.bus._send_request(PollingRequest(1, 0, Command.POSITION_MOVE, (spec.scale.deg_to_ticks(60.0), 1000)))
    assert rig.bus.wait_until_done(timeout_s=3.0)
    assert rig.bank.joint_position_deg("neck_pitch") == pytest.approx(22.0, abs=0.01)


def test_moves_are_ignored_by_idle_boards(rig):
    rig.bus._send_request(PollingRequest(1, 0, Command.POSITION_MOVE, (0, 1000)))
    rig.clock.sleep(0.2)
    assert rig.bank.joint_position_deg("neck_pitch") == 5.0
    assert rig.emu.counts["moves_ignored_mode"] == 1


def test_inhibit_refuses_and_stops(rig):
    rig.bus.activate()
    rig.bus.move_to({"neck_yaw": -40.0}, 50.0)
    rig.clock.sleep(0.2)
    rig.bus.inhibit_motion("guard tripped: distance 0.01 m < margin")
    with pytest.raises(LimitError, match="inhibited"):
        rig.bus.move_to({"neck_yaw": 0.0})
    rig.clock.sleep(0.3)
    stopped = rig.bank.joint_position_deg("neck_yaw")
    assert stopped > -39.0 and not rig.bank.joint_moving("neck_yaw")
    rig.bus.release_motion()
    rig.bus.move_to({"neck_yaw": 0.0})
    assert rig.bus.wait_until_done(timeout_s=3.0)
    assert rig.bank.joint_position_deg("neck_yaw") == pytest.approx(0.0, abs=0.05)


def test_position_direct_streaming(rig):
    rig.bus.activate()
    with pytest.raises(DeviceError, match="DIRECT"):
        rig.bus.move_direct({"neck_pitch": 5.1})
    rig.bus.set_control_mode(ControlMode.DIRECT, ["neck_pitch"])
    # a 10 deg jump in one step implies 1000 deg/s: refused, nothing sent
    with pytest.raises(LimitError, match="exceeds"):
        rig.bus.move_direct({"neck_pitch": 15.0})
    # a 50 deg/s ramp at 100 Hz is followed; the plant lags by at most a couple of set points
    for k in range(1, 31):
        rig.bus.move_direct({"neck_pitch": 5.0 + 0.5 * k})
        rig.clock.sleep(0.01)
        assert abs(rig.bank.joint_position_deg("neck_pitch") - (5.0 + 0.5 * k)) < 1.5
    with pytest.raises(LimitError, match="outside"):
        rig.bus.move_direct({"neck_pitch": 22.5})
    rig.clock.sleep(0.2)
    assert rig.bank.joint_position_deg("neck_pitch") == pytest.approx(20.0, abs=0.01)
    assert rig.bus.position("neck_pitch").value == pytest.approx(20.0, abs=0.01)
    assert rig.emu.counts["moves_ignored_mode"] == 0


def test_polls_time_out_when_the_boards_are_gone(rig):
    rig.emu.close()
    with pytest.raises(DeviceTimeout, match="GET_ENCODER_POSITION to neck_pitch"):
        rig.bus.read_encoder("neck_pitch")
    assert rig.bus.stats["poll_retries"] == rig.config.retries
    # and the positions go stale instead of being handed back as if fresh
    rig.clock.sleep(0.1)
    with pytest.raises(StaleReadingError):
        rig.bus.positions()
    assert rig.bus.latest("neck_pitch") is not None


def test_malformed_and_foreign_frames_are_counted_not_fatal(rig):
    other = can.Bus(interface="virtual", channel=rig.config.channel)
    try:
        other.send(can.Message(arbitration_id=0x111, data=b"\x01\x02\x03", is_extended_id=False))  # short POSITION
        other.send(can.Message(arbitration_id=0x001, data=b"\x7f", is_extended_id=False))  # unknown command
        other.send(can.Message(arbitration_id=0x12345, data=b"", is_extended_id=True))
        other.send(can.Message(arbitration_id=0x1F1, data=bytes(8), is_extended_id=False))  # board 15: not ours
        other.send(can.Message(arbitration_id=0x004, is_error_frame=True))  # controller problem
        f = encode(PollingRequest(1, 0, Command.STOP_TRAJECTORY))
        other.send(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False))
        rig.clock.sleep(0.01)
        assert rig.bus.stats["malformed"] == 2  # short POSITION, unknown command
        assert rig.bus.stats["frames_ignored"] == 3  # extended id, a board that is not ours, a host's request
        assert rig.bus.stats["error_frames"] == 1
        assert rig.bus.state is DeviceState.CONNECTED
        assert rig.bus.position("neck_pitch").value == pytest.approx(5.0, abs=0.01)
    finally:
        other.shutdown()


# ------------------------------------------------------------------ faults


def test_frame_loss_is_survived_by_retries_and_verification():
    r = make_rig(faults=CanFaultConfig(seed=3, frame_loss=0.1))
    try:
        r.bus.activate()
        for k in range(6):
            target = -25.0 + 8.0 * k
            r.bus.move_to({"neck_pitch": target, "neck_yaw": -target}, 100.0)
            assert r.bus.wait_until_done(timeout_s=5.0)
            assert r.bank.joint_position_deg("neck_pitch") == pytest.approx(target, abs=0.01)
            assert r.bank.joint_position_deg("neck_yaw") == pytest.approx(-target, abs=0.05)
        assert r.emu.fault_counts["frames_lost"] > 0 and r.emu.fault_counts["commands_lost"] > 0
        assert r.bus.stats["poll_retries"] > 0
        assert r.bus.stats["resent_commands"] > 0  # lost moves or mode changes were noticed and sent again
    finally:
        r.close()


def test_delay_is_tolerated():
    r = make_rig(faults=CanFaultConfig(seed=1, delay_s=0.004, delay_jitter_s=0.004))
    try:
        r.bus.activate()
        r.bus.move_to({"neck_roll": 15.0}, 80.0)
        assert r.bus.wait_until_done(timeout_s=3.0)
        reading = r.bus.position("neck_roll")
        assert reading.value == pytest.approx(15.0, abs=0.01)
        assert r.emu.fault_counts["frames_delayed"] > 0
    finally:
        r.close()


def test_silent_board_goes_stale_and_comes_back(rig):
    rig.bus.activate()
    rig.emu.set_silent(2, True)
    rig.clock.sleep(0.1)
    assert rig.bus.is_stale("neck_yaw") and not rig.bus.is_stale("neck_pitch")
    with pytest.raises(StaleReadingError, match="neck_yaw"):
        rig.bus.move_to({"neck_yaw": 1.0, "neck_pitch": 1.0})
    rig.clock.sleep(0.01)
    assert not rig.bank.joint_moving("neck_pitch")  # the refusal sent nothing, not even for the healthy joint
    rig.bus.move_to({"neck_pitch": 1.0})  # joints of healthy boards still move
    rig.clock.sleep(0.01)
    assert rig.bank.joint_moving("neck_pitch")
    rig.emu.set_silent(2, False)
    rig.clock.sleep(0.01)
    assert not rig.bus.is_stale("neck_yaw")
    assert rig.bus.stats["stale_refusals"] == 1


def test_bus_off_faults_the_driver_and_recovers():
    r = make_rig(faults=CanFaultConfig(seed=0, bus_off=((0.5, 2.0),)))
    try:
        r.bus.activate()
        while r.clock.now() < 0.55:
            r.clock.sleep(0.01)
        assert r.bus.state is DeviceState.FAULT
        assert "bus-off" in r.bus.fault_reason
        with pytest.raises(DeviceFault):
            r.bus.move_to({"neck_pitch": 0.0})
        with pytest.raises(StaleReadingError):
            r.bus.positions()
        with pytest.raises(DeviceFault, match="still no position data"):
            r.bus.recover()  # the bus is still off (recover waits connect_timeout_s = 1 s)
        assert r.bus.state is DeviceState.FAULT
        while r.clock.now() < 2.55:
            r.clock.sleep(0.01)
        r.bus.recover()
        assert r.bus.state is DeviceState.CONNECTED
        r.bus.activate()
        r.bus.move_to({"neck_pitch": 0.0})
        assert r.bus.wait_until_done(timeout_s=3.0)
        assert r.bank.joint_position_deg("neck_pitch") == pytest.approx(0.0, abs=0.01)
        assert r.emu.fault_counts["bus_off_periods"] == 1 and r.bus.stats["bus_off"] == 1
    finally:
        r.close()


def test_random_faults_are_injected_and_noticed():
    r = make_rig(
        faults=CanFaultConfig(seed=5, frame_loss=0.05, bus_off_mean_interval_s=2.0, bus_off_duration_s=0.1,
                              silent_mean_interval_s=1.0, silent_duration_s=0.2),
        connect_timeout_s=2.0,
    )
    try:
        stale_seen = 0
        for _ in range(1000):
            r.clock.sleep(0.01)
            stale_seen += any(r.bus.is_stale(n) for n in TEST_JOINTS)
        assert r.emu.fault_counts["bus_off_periods"] >= 1
        assert r.emu.fault_counts["silent_periods"] >= 3
        assert r.bus.stats["bus_off"] == r.emu.fault_counts["bus_off_periods"]
        assert stale_seen > 0
        if r.bus.state is DeviceState.FAULT:
            r.bus.recover()
        r.bus.activate()
        r.bus.move_to({"neck_roll": 5.0})
    finally:
        r.close()


def test_fault_config_validation():
    assert not CanFaultConfig().any
    where = "sim.toml: [faults.can]"
    cfg = CanFaultConfig.from_dict({"seed": 2, "frame_loss": 0.05, "bus_off": [[1.0, 0.5]]}, where=where)
    assert cfg.bus_off == ((1.0, 0.5),) and cfg.any
    with pytest.raises(FaultConfigError, match=r"^sim.toml: \[faults.can\].frame_loss: must be a number in \[0.0, 1"):
        CanFaultConfig.from_dict({"frame_loss": 1.5}, where=where)
    with pytest.raises(FaultConfigError, match="loss: unknown field"):
        CanFaultConfig.from_dict({"loss": 0.1})
    with pytest.raises(FaultConfigError, match="silent"):
        CanFaultConfig.from_dict({"silent": [[0, 1.0, 1.0]]})


# ------------------------------------------------------------------ determinism


def _scenario(seed: int) -> tuple:
    r = make_rig(faults=CanFaultConfig(seed=seed, frame_loss=0.05, delay_s=0.001, delay_jitter_s=0.002,
                                       silent_mean_interval_s=0.5, silent_duration_s=0.1))
    trace = []
    r.bus.add_listener(lambda name, rd: trace.append((name, rd.value, round(rd.timestamp, 9), rd.sequence)))
    try:
        r.bus.activate()
        for target in (10.0, -15.0, 3.0):
            try:
                r.bus.move_to({n: target for n in TEST_JOINTS}, 60.0)
            except StaleReadingError:
                trace.append(("refused", r.clock.now()))
            r.bus.wait_until_done(timeout_s=2.0)
        return tuple(trace), dict(r.emu.fault_counts), dict(r.bus.stats), r.clock.now()
    finally:
        r.close()


def test_lockstep_runs_are_reproducible():
    a, b, c = _scenario(11), _scenario(11), _scenario(12)
    assert a == b
    assert a[1] != c[1] or a[0] != c[0]
    assert a[1]["frames_lost"] > 0


def test_close_is_idempotent_and_final(rig):
    rig.bus.close()
    rig.bus.close()
    with pytest.raises(NotConnectedError):
        rig.bus.stop()
    with pytest.raises(NotConnectedError):
        rig.bus.is_stale("neck_pitch")


def test_receive_path_takes_any_frame():
    """Random frames (any id, length, flags) are decoded, counted or ignored; nothing else happens."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    r = make_rig()
    try:

        @settings(max_examples=400, deadline=None)
        @given(st.integers(0, 0x1FFFFFFF), st.binary(max_size=8), st.booleans(), st.booleans(), st.booleans())
        def feed(can_id, data, extended, remote, error):
            msg = can.Message(
                arbitration_id=can_id if extended else can_id & 0x7FF,
                data=data,
                is_extended_id=extended,
                is_remote_frame=remote,
                is_error_frame=error,
                check=False,
            )
            r.bus._handle(msg, r.clock.now())

        feed()
        s = r.bus.stats
        assert s["frames_received"] == (
            s["broadcasts"] + s["status_broadcasts"] + s["replies"] + s["malformed"] + s["frames_ignored"]
            + s["error_frames"]
        )
        assert s["malformed"] > 0 and s["error_frames"] > 0
    finally:
        r.close()
