"""Device profiles: the built-in ones load, and every mistake is one line naming file, section and field."""

from __future__ import annotations

import dataclasses
import enum
import re
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import description as kin
from drivers.profile import (
    ProfileError,
    builtin_profiles,
    convert_value,
    from_table,
    load_profile,
    parse_profile,
    pose_from_xyz_rpy,
    register_device_type,
)

SIM_TEXT = (Path(__file__).resolve().parents[2] / "drivers" / "profiles" / "sim.toml").read_text()
HEAD_JOINTS = ["neck_pitch", "neck_roll", "neck_yaw", "eyes_tilt", "eyes_version", "eyes_vergence"]


def parse(text: str):
    return parse_profile(text, path=Path("bad.toml"))


def error_of(text: str) -> str:
    with pytest.raises(ProfileError) as info:
        parse(text)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("profile bad.toml:")
    return msg


def edit(old: str, new: str, text: str = SIM_TEXT, count: int = 1) -> str:
    assert old in text, old
    return text.replace(old, new, count)


# ---- the built-in profiles ------------------------------------------------------------------------
def test_builtin_profiles_are_listed():
    assert {"sim", "sim-dxl", "hardware-example"} <= set(builtin_profiles())


@pytest.mark.parametrize("name", ["sim", "sim-dxl", "hardware-example"])
def test_builtin_profiles_load_with_limits_for_every_driven_joint(name):
    p = load_profile(name)
    assert p.name == name and p.model == "icub-v2" and p.placer_model.startswith("katana")
    assert set(p.joints) == {"head", "torso", "left_arm"}
    assert p.joint_names["joints.head"] == HEAD_JOINTS
    assert set(p.joint_names["joints.torso"]) == {"torso_pitch", "torso_roll", "torso_yaw"}
    driven = [j for names in p.joint_names.values() for j in names]
    assert len(driven) == 21 and set(driven) <= set(p.limits)
    for lim in p.limits.values():
        assert lim.min_deg < lim.max_deg and lim.max_speed_deg_s > 0 and lim.max_jerk_deg_s3 > lim.max_accel_deg_s2
    for j in driven:
        if j in kin.HUMANOID_JOINT_LIMITS_DEG:
            assert (p.limits[j].min_deg, p.limits[j].max_deg) == kin.HUMANOID_JOINT_LIMITS_DEG[j]
        else:
            lo, hi = kin.KATANA_MOTOR_LIMITS_DEG[j]
            assert lo <= p.limits[j].min_deg < p.limits[j].max_deg <= hi
    assert np.allclose(p.root_T_placer_base, kin.NOMINAL_LAYOUT.root_T_katana_base())
    assert p.stereo.left == "left" and p.stereo.right == "right" and 0 < p.stereo.max_skew_s < 0.02


def test_sim_profile_configs_take_the_host_endpoints():
    p = load_profile("sim")
    assert p.simulated and p.sim["host"] == "sim_devices.host:start"
    head = p.device_config("joints.head", {"can_head": "chan-7"})
    assert head.channel == "chan-7" and head.interface == "virtual"
    assert head.joints["neck_pitch"].min_deg == -30.0  # copied from [limits]
    assert head.joints["eyes_vergence"].encoder_ticks_per_deg == pytest.approx(182.044)
    placer = p.device_config("placer", {"katana_port": "/dev/pts/42"})
    assert placer.port == "/dev/pts/42" and placer.baudrate == 57600
    assert placer.limits_deg["katana_m2"] == (-7.7, 124.2)
    cam = p.device_config("cameras.left", {"camera_left": "node-1"})
    assert (cam.node, cam.width_px, cam.height_px, cam.fps) == ("node-1", 640, 480, 30.0)
    with pytest.raises(ProfileError, match=r"\[joints.head\] channel: the simulated host gives no endpoint 'can_head'"):
        p.device_config("joints.head", {"other": "x"})


def test_sim_dxl_puts_the_head_on_dynamixel():
    p = load_profile("sim-dxl")
    assert p.joints["head"].type == "dynamixel" and p.joints["torso"].type == "can_joints"
    cfg = p.device_config("joints.head", {"dxl_port": "/dev/pts/1"})
    assert [j.id for j in cfg.joints.values()] == [1, 2, 3, 4, 5, 6]
    assert cfg.joints["neck_yaw"].max_deg == 45.0


def test_hardware_example_names_real_devices_and_no_simulation():
    p = load_profile("hardware-example")
    assert p.sim is None
    assert all(not s.placeholders() for s in p.sections())
    head = p.device_config("joints.head")
    assert (head.interface, head.channel, head.bitrate) == ("socketcan", "can0", 1_000_000)
    assert p.device_config("placer").port == "/dev/ttyUSB0"
    assert [p.device_config(f"cameras.{c}").device for c in ("left", "right")] == ["/dev/video0", "/dev/video1"]
    assert p.cameras["left"].type == "v4l2"


def test_a_profile_loads_from_a_path(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text(SIM_TEXT)
    p = load_profile(f)
    assert p.path == f and p.label == "profile mine.toml"
    assert load_profile(p) is p


# ---- errors ----------------------------------------------------------------------------------------
def test_unknown_profile_is_one_line():
    with pytest.raises(ProfileError) as info:
        load_profile("nope")
    assert str(info.value) == ("unknown profile 'nope': not a file, and not one of: "
                               + ", ".join(builtin_profiles()))


def test_missing_file(tmp_path):
    with pytest.raises(ProfileError, match=r"profile .*missing.toml: no such file"):
        load_profile(tmp_path / "missing.toml")


def test_toml_syntax_error_names_the_line():
    assert re.search(r"line \d+", error_of(SIM_TEXT + "\n[broken\n"))


def test_the_field_of_a_bad_value_is_named():
    msg = error_of(edit("bitrate = 1000000", 'bitrate = "fast"'))
    assert msg.startswith("profile bad.toml: [joints.head] bitrate:") and "fast" in msg
    msg = error_of(edit("width_px = 640", 'width_px = "big"'))
    assert msg == 'profile bad.toml: [cameras.left] width_px: expected an integer, got "big"'
    msg = error_of(edit("joints.neck_roll = { address = 1, axis = 1 }", "joints.neck_roll = { address = 1, axis = 2 }"))
    assert msg.startswith("profile bad.toml: [joints.head] joints.neck_roll.axis:")
    msg = error_of(edit('pixelformat = "BGR3"', 'pixelformat = "RGBA32"'))
    assert msg.startswith("profile bad.toml: [cameras.left] pixelformat:")
    assert error_of(edit("max_skew_s = 0.005", "max_skew_s = -1.0")).startswith(
        "profile bad.toml: [stereo] max_skew_s:")


def test_structural_mistakes():
    assert "[camera] unknown section" in error_of(SIM_TEXT + "\n[camera]\nx = 1\n")
    msg = error_of(edit('type = "can_joints"', 'type = "canbus"'))
    assert '[joints.head] type: unknown device type "canbus"' in msg
    assert "[joints.head] type: 'virtual' is a camera device, not a joints one" in error_of(
        edit('type = "can_joints"', 'type = "virtual"'))
    assert "[stereo] right: no camera [cameras.rightt]" in error_of(edit('right = "right"', 'right = "rightt"'))
    assert "[profile] colour: unknown field" in error_of(edit('model = "icub-v2"', 'colour = "red"'))
    assert "[placer_base] xyz_m: expected an array of 3 values, got 2" in error_of(
        edit("xyz_m = [-0.66, -0.06, -0.10]", "xyz_m = [-0.66, -0.06]"))
    msg = error_of(edit('host = "sim_devices.host:start"', 'host = "nowhere"'))
    assert "[sim] host: expected an entry point" in msg


def test_limits_are_required_valid_and_given_once():
    no_limit = "\n".join(line for line in SIM_TEXT.splitlines() if not line.startswith("neck_yaw = "))
    assert "[limits.neck_yaw] missing" in error_of(no_limit)
    msg = error_of(edit("neck_pitch = { min_deg = -30.0,", "neck_pitch = { min_deg = 30.0,"))
    assert msg.startswith("profile bad.toml: [limits.neck_pitch] min_deg, max_deg:")
    msg = error_of(edit("joints.neck_pitch = { address = 1, axis = 0 }",
                        "joints.neck_pitch = { address = 1, axis = 0, max_deg = 40.0 }"))
    assert "[joints.head] joints.neck_pitch max_deg: 40.0 differs from [limits.neck_pitch] max_deg 22.0" in msg
    # repeating the same value is fine
    parse(edit("joints.neck_pitch = { address = 1, axis = 0 }",
               "joints.neck_pitch = { address = 1, axis = 0, max_deg = 22.0 }"))


def test_a_joint_driven_twice_is_refused():
    msg = error_of(edit("joints.torso_pitch = { address = 5, axis = 0 }",
                        "joints.neck_pitch = { address = 5, axis = 0 }"))
    assert "joints.neck_pitch: already driven by [joints.head]" in msg


def test_sim_endpoints_need_a_sim_section():
    text = SIM_TEXT[: SIM_TEXT.index("\n[sim]\n")] + "\n" + SIM_TEXT[SIM_TEXT.index("\n[joints.head]\n"):]
    msg = error_of(text)
    assert "[joints.head] channel: '${sim.can_head}' needs a simulated host" in msg


# ---- the registry and the table converter ------------------------------------------------------------
class Mode(enum.Enum):
    FAST = 1
    SLOW = 2


@dataclasses.dataclass
class Inner:
    gain: float = 1.0


@dataclasses.dataclass
class GadgetConfig:
    port: str
    rate_hz: int = 10
    mode: Mode = Mode.FAST
    policy: Literal["refuse", "clamp"] = "refuse"
    window: tuple[float, float] = (0.0, 1.0)
    extra: float | None = None
    inner: Inner = dataclasses.field(default_factory=Inner)

    def validate(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz: expected > 0, got {self.rate_hz}")


class Gadget:
    def __init__(self, config, clock):
        self.config, self.clock = config, clock


def test_from_table_checks_types_and_names_the_field():
    g = from_table(GadgetConfig, {"port": "p", "mode": "slow", "window": [1, 2], "inner": {"gain": 3}}, "[x]")
    assert (g.mode, g.window, g.inner.gain, g.policy, g.extra) == (Mode.SLOW, (1.0, 2.0), 3.0, "refuse", None)
    cases = {
        "[x] port: missing (required)": {},
        "[x] rate_hz: expected an integer, got 1.5": {"port": "p", "rate_hz": 1.5},
        "[x] rate_hz: expected > 0, got 0": {"port": "p", "rate_hz": 0},
        '[x] policy: expected one of "refuse", "clamp", got "drop"': {"port": "p", "policy": "drop"},
        "[x] inner.gain: expected a number, got true": {"port": "p", "inner": {"gain": True}},
        "[x] colour: unknown field": {"port": "p", "colour": 1},
        "[x] window[1]: expected a number, got \"a\"": {"port": "p", "window": [0, "a"]},
    }
    for expected, table in cases.items():
        with pytest.raises(ValueError) as info:
            from_table(GadgetConfig, table, "[x]")
        assert str(info.value).startswith(expected), (str(info.value), expected)


def test_convert_value_unions_and_bools():
    assert convert_value(3, str | int, "f") == 3
    assert convert_value("a", str | int, "f") == "a"
    with pytest.raises(ValueError, match="f: expected a string or an integer"):
        convert_value(1.5, str | int, "f")
    with pytest.raises(ValueError, match="f: expected an integer, got true"):
        convert_value(True, int, "f")


def test_a_new_device_type_plugs_in_by_name():
    register_device_type("test_gadget", GadgetConfig, Gadget, kind="placer", replace=True)
    text = edit('[placer]\ntype = "katana"\nport = "${sim.katana_port}"\nbaudrate = 57600\nread_timeout_s = 0.3\n'
                'retries = 3\n', '[placer]\ntype = "test_gadget"\nport = "${sim.gadget}"\nrate_hz = 50\n')
    p = parse(text)
    cfg = p.device_config("placer", {"gadget": "/dev/gadget"})
    assert (cfg.port, cfg.rate_hz) == ("/dev/gadget", 50)
    dev = p.placer.device_type.create(cfg, name="placer", clock="clk")
    assert isinstance(dev, Gadget) and dev.clock == "clk"
    assert p.joint_names.get("placer") is None  # no joint limits to copy for this type
    msg = error_of(edit("rate_hz = 50", "rate_hz = 0", text))
    assert msg == "profile bad.toml: [placer] rate_hz: expected > 0, got 0"


def test_pose_from_xyz_rpy_matches_the_urdf_convention():
    t = pose_from_xyz_rpy((0.1, 0.2, 0.3), (10.0, -20.0, 30.0))
    expected = kin.translation(0.1, 0.2, 0.3) @ kin.rpy_matrix(*np.radians([10.0, -20.0, 30.0]))
    assert np.allclose(t, expected)


# ---- nothing but ProfileError comes out of a damaged profile -----------------------------------------
_LINES = SIM_TEXT.splitlines()
_VALUE_LINES = [i for i, line in enumerate(_LINES) if " = " in line and not line.lstrip().startswith("#")]
_JUNK = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True), st.text(max_size=8), st.booleans(),
                  st.just("[1, 2]"), st.just("{ a = 1 }"), st.just('"${sim.nowhere}"'), st.just("[]"))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if v == v and abs(v) != float("inf") else "nan"
    if isinstance(v, str) and v[:1] in "[{\"":
        return v
    return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(_VALUE_LINES), _JUNK), min_size=1, max_size=3))
def test_damaged_profiles_raise_only_profile_errors(changes):
    lines = list(_LINES)
    for i, value in changes:
        key = lines[i].split(" = ", 1)[0]
        lines[i] = f"{key} = {_toml_value(value)}"
    try:
        parse("\n".join(lines))
    except ProfileError as exc:
        assert "\n" not in str(exc)


# ---- overrides (load_profile(..., overrides=...) and the commands' --set) ---------------------------
def test_overrides_change_a_field_before_validation():
    p = load_profile("sim", overrides={"joints.head.bitrate": 500000, "sim.seed": 7})
    assert p.device_config("joints.head", {"can_head": "c"}).bitrate == 500000 and p.sim["seed"] == 7
    assert load_profile("sim").device_config("joints.head", {"can_head": "c"}).bitrate == 1000000
    again = load_profile(p, overrides={"joints.torso.stale_after_s": 0.08})
    assert again.device_config("joints.torso", {"can_torso": "t"}).stale_after_s == 0.08
    assert again.device_config("joints.head", {"can_head": "c"}).bitrate == 500000  # earlier overrides stay


def test_a_mapping_override_merges_into_its_table():
    p = load_profile("sim", overrides={"joints": {"head": {"stale_after_s": 0.2}}})
    head = p.device_config("joints.head", {"can_head": "c"})
    assert head.stale_after_s == 0.2 and head.joint_names == tuple(HEAD_JOINTS)


def test_a_bad_override_is_the_same_one_line_error():
    with pytest.raises(ProfileError) as info:
        load_profile("sim", overrides={"joints.head.bitrate": "fast"})
    assert str(info.value).startswith("profile sim.toml: [joints.head] bitrate:") and "\n" not in str(info.value)
    with pytest.raises(ProfileError, match=r"profile sim.toml: override 'sim.seed.x': sim.seed is a value"):
        load_profile("sim", overrides={"sim.seed.x": 1})


def test_set_assignments_read_values_as_toml():
    from drivers.profile_overrides import OverrideError, parse_assignments

    got = parse_assignments(["joints.head.bitrate=500000", "sim.renderer=tiny", "a.b=true", "c=[1, 2]", 'd="x y"'])
    assert got == {"joints.head.bitrate": 500000, "sim.renderer": "tiny", "a.b": True, "c": [1, 2], "d": "x y"}
    with pytest.raises(OverrideError, match="expected key=value"):
        parse_assignments(["joints.head.bitrate"])


@pytest.mark.parametrize("module", ["tools.collect_rp", "tools.reach_demo", "tools.calibrate_cameras"])
def test_the_commands_with_devices_take_set(module):
    import importlib

    from tools.profile_args import profile_overrides

    args = importlib.import_module(module).build_parser().parse_args(
        ["--devices", "sim", "--out", "x", "--set", "joints.head.bitrate=500000", "--set", "sim.seed=3"])
    assert profile_overrides(args) == {"joints.head.bitrate": 500000, "sim.seed": 3}
