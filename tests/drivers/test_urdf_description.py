"""The robots' URDF files as the description: named in the profiles, read and checked, limits and frames."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from drivers import description as desc
from drivers.description.urdf import (
    HUMANOID_FRAME_LINKS,
    HUMANOID_URDF_JOINTS,
    NOMINAL_FILES,
    NOMINAL_HUMANOID_URDF,
    NOMINAL_PLACER_URDF,
    URDF_DECIMALS,
    OriginEdit,
    UrdfDocument,
    UrdfError,
)
from drivers.profile import ProfileError, load_profile, parse_profile

PROFILES = ("sim", "sim-dxl", "hardware-example")


@pytest.mark.parametrize("name", PROFILES)
def test_builtin_profiles_name_the_shipped_urdfs(name):
    files = load_profile(name).description_files
    assert files.humanoid_urdf == NOMINAL_HUMANOID_URDF
    assert files.placer_urdf == NOMINAL_PLACER_URDF


def _sim_text() -> str:
    return load_profile("sim").path.read_text(encoding="utf-8")


def test_profile_file_beside_it_wins(tmp_path):
    own = tmp_path / "my_robot.urdf"
    own.write_text(NOMINAL_HUMANOID_URDF.read_text(encoding="utf-8"), encoding="utf-8")
    prof = tmp_path / "mine.toml"
    prof.write_text(_sim_text().replace('humanoid_urdf = "icub_v2.urdf"', 'humanoid_urdf = "my_robot.urdf"'),
                    encoding="utf-8")
    assert load_profile(prof).description_files.humanoid_urdf == own.resolve()


@pytest.mark.parametrize(
    "old, new, message",
    [
        ('humanoid_urdf = "icub_v2.urdf"', 'humanoid_urdf = "nope.urdf"',
         "[description] humanoid_urdf: nope.urdf: no such file"),
        ('placer_urdf = "katana_450.urdf"', 'placer_urdf = "icub_v2.urdf"', "joint 'katana_m1' missing"),
        ('placer_urdf = "katana_450.urdf"', 'placer_urdf = 3', "[description] placer_urdf: expected a file name"),
        ('placer_urdf = "katana_450.urdf"', 'placer_urdf = "katana_450.urdf"\nmesh = "x"', "mesh: unknown field"),
    ],
)
def test_profile_description_errors_name_the_field(old, new, message):
    with pytest.raises(ProfileError) as e:
        parse_profile(_sim_text().replace(old, new))
    assert message in str(e.value) and "\n" not in str(e.value)


def test_broken_urdf_is_refused_with_file_and_line(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<?xml version="1.0"?>\n<robot name="x">\n  <link name="a">\n</robot>\n', encoding="utf-8")
    with pytest.raises(UrdfError, match=r"bad.urdf: not valid XML \(line 4"):
        UrdfDocument.read(bad)
    bad.write_text('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
                   '<parent link="a"/><child link="b"/><origin xyz="0 0 nan"/></joint></robot>', encoding="utf-8")
    with pytest.raises(UrdfError, match="joint 'j' origin xyz: expected 3 finite numbers"):
        UrdfDocument.read(bad)


def test_urdf_limits_are_the_robots_limits():
    lim = NOMINAL_FILES.humanoid().limits_deg()
    for name, (lo, hi) in desc.HUMANOID_JOINT_LIMITS_DEG.items():
        if name in lim:
            assert lim[name] == pytest.approx((lo, hi), abs=1e-8)
    assert set(HUMANOID_URDF_JOINTS) <= set(lim)
    klim = NOMINAL_FILES.placer().limits_deg()
    for name, (lo, hi) in desc.KATANA_MOTOR_LIMITS_DEG.items():
        assert klim[name] == pytest.approx((lo, hi), abs=1e-8)


def test_camera_frames_are_fixed_links():
    doc = NOMINAL_FILES.humanoid()
    for frame in ("left_camera", "right_camera"):
        assert frame in doc.links and HUMANOID_FRAME_LINKS[frame] == frame
        (joint,) = [j for j in doc.joints.values() if j.child == frame]
        assert joint.kind == "fixed"


def test_shipped_files_use_fixed_precision():
    for path in (NOMINAL_HUMANOID_URDF, NOMINAL_PLACER_URDF):
        text = path.read_text(encoding="utf-8")
        numbers = re.findall(r'(?:xyz|rpy)="([^"]*)"', text)
        assert numbers
        for group in numbers:
            for v in group.split():
                assert len(v.partition(".")[2]) <= URDF_DECIMALS and "e" not in v, (path.name, v)


def test_origin_edit_composes_and_rounds():
    doc = NOMINAL_FILES.placer()
    turn = OriginEdit.turn_z(math.radians(2.0))
    shift = OriginEdit.shift((0.001, 0.0, -0.002))
    out = doc.edited({"katana_m3": shift.then(turn)})
    want = shift.pre @ doc.joints["katana_m3"].origin @ turn.post
    np.testing.assert_allclose(out.joints["katana_m3"].origin, want, atol=1e-9)
    np.testing.assert_allclose(out.joints["katana_m2"].origin, doc.joints["katana_m2"].origin, atol=0)
    with pytest.raises(UrdfError, match="cannot edit joint 'nope'"):
        doc.edited({"nope": turn})
