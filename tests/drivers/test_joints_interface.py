"""Every joint bus presents the one ``Joints`` interface; the generic drivers know no robot."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from drivers.base import ManualClock
from drivers.can_joints import CanJointsConfig, JointBus
from drivers.dynamixel import DynamixelJoints
from drivers.joints import Joints, JointsBase
from drivers.profile import load_profile
from drivers.profiles.icub_can import HUMANOID_ADDRESS_MAP, head_torso_config
from drivers.validation import check_table
from tests.drivers.can.can_rig import TEST_JOINTS
from tests.drivers.dynamixel.dxl_rig import head_config

ROOT = Path(__file__).resolve().parents[2]


def test_both_buses_are_joints_on_the_one_base():
    can_bus = JointBus(CanJointsConfig(joints=dict(TEST_JOINTS), channel="x"), ManualClock())
    dxl = DynamixelJoints(head_config("/dev/null"), ManualClock())
    for bus in (can_bus, dxl):
        assert isinstance(bus, Joints) and isinstance(bus, JointsBase)
        assert bus.limits_deg(bus.joint_names[0]) == (bus.spec(bus.joint_names[0]).min_deg,
                                                      bus.spec(bus.joint_names[0]).max_deg)
        with pytest.raises(KeyError, match="no joint named 'elbow'"):
            bus.spec("elbow")


def test_the_can_driver_names_no_icub_joint():
    source = "".join(p.read_text() for p in (ROOT / "drivers" / "can_joints").glob("*.py"))
    assert not re.search(r"[\"'](neck|eyes|torso|l_shoulder|l_elbow|l_wrist)_?\w*[\"']", source)


def test_the_icub_placement_is_the_sim_profiles():
    prof = load_profile("sim")
    for part in ("head", "torso", "left_arm"):
        cfg = prof.device_config(f"joints.{part}", {f"can_{part}": "c"})
        for name, spec in cfg.joints.items():
            assert HUMANOID_ADDRESS_MAP[name] == (spec.address, spec.axis)
    limits = {n: (-10.0, 10.0) for n in HUMANOID_ADDRESS_MAP}
    cfg = head_torso_config(limits, dict.fromkeys(limits, 50.0), channel="x")
    assert set(cfg.joint_names) == {n for n in HUMANOID_ADDRESS_MAP if not n.startswith("l_")}


def test_check_table_errors_in_both_styles():
    with pytest.raises(ValueError) as info:
        check_table(CanJointsConfig, {"bitrate": "fast"}, "f.toml [bus]", skip=("joints",))
    assert str(info.value) == "f.toml [bus].bitrate: must be an integer, got 'fast'"
    with pytest.raises(ValueError) as info:
        check_table(CanJointsConfig, {"bitrate": "fast"}, "f.toml: [bus]", style="profile", skip=("joints",))
    assert str(info.value) == 'f.toml: [bus] bitrate: expected an integer, got "fast"'
    assert check_table(CanJointsConfig, {"stale_after_s": 1}, "w", skip=("joints",)) == {"stale_after_s": 1.0}
