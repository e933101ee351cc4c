"""``docs/porting.md`` and the example hardware profile agree; the guide's code works.

Marked snippets of the guide are checked:

* ``<!-- check: example -->`` TOML: every value it shows is the example profile's value;
* ``<!-- check: variant -->`` TOML: an alternative section; merged into the example profile, the
  result must load with ``drivers.profile`` and carry the variant's values;
* ``<!-- check: run -->`` Python: runs, and its placer-base fit recovers a known transform.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from drivers.profile import builtin_profiles, parse_profile, pose_from_xyz_rpy

ROOT = Path(__file__).resolve().parents[2]
GUIDE = ROOT / "docs" / "porting.md"
EXAMPLE = builtin_profiles()["hardware-example"]
_BLOCK = re.compile(r"<!-- check: (\w+) -->\s*```(\w+)\n(.*?)```", re.S)


def _blocks(kind: str) -> list[str]:
    return [body for k, lang, body in _BLOCK.findall(GUIDE.read_text()) if k == kind]


def _leaves(d: dict, prefix: tuple = ()) -> dict[tuple, object]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_leaves(v, prefix + (k,)))
        else:
            out[prefix + (k,)] = v
    return out


def test_the_guide_has_checked_snippets():
    assert len(_blocks("example")) >= 5
    assert _blocks("variant") and _blocks("run")
    text = GUIDE.read_text()
    for needle in ("ip link set can0 type can bitrate 1000000", "ip link set up can0", "dialout", "udev",
                   "--list-formats-ext", "YUYV", "MJPG", "BGR3", "buffers", "[placer_base]",
                   "pytest tests/hardware --profile", "HW_ALLOW_MOTION=1", "calibrat"):
        assert needle in text, needle


def test_the_example_profile_loads():
    p = parse_profile(EXAMPLE.read_text(), path=EXAMPLE)
    assert p.sim is None and p.placer is not None and p.stereo is not None


@pytest.mark.parametrize("i", range(len(_blocks("example"))))
def test_example_snippets_are_the_example_profiles_lines(i):
    snippet = tomllib.loads(_blocks("example")[i])
    example = _leaves(tomllib.loads(EXAMPLE.read_text()))
    for key, value in _leaves(snippet).items():
        assert key in example, f"{'.'.join(key)} is not in {EXAMPLE.name}"
        assert example[key] == value, f"{'.'.join(key)}: guide {value!r}, {EXAMPLE.name} {example[key]!r}"


@pytest.mark.parametrize("i", range(len(_blocks("variant"))))
def test_variant_snippets_make_a_valid_profile(i):
    variant = tomllib.loads(_blocks("variant")[i])
    p = parse_profile(EXAMPLE.read_text(), label="porting.md variant", overrides=variant)
    for section, table in variant.items():
        for part, fields in table.items():
            cfg = p.device_config(f"{section}.{part}")
            for k, v in fields.items():
                got = getattr(cfg, k)
                assert (dict(got) if isinstance(v, dict) else got) == v, f"[{section}.{part}] {k}"


def test_placer_base_fit_recovers_a_known_transform():
    (code,) = _blocks("run")
    ns: dict = {}
    exec(compile(code, str(GUIDE), "exec"), ns)  # noqa: S102 - the guide's own snippet
    fit_rigid, xyz_rpy_deg = ns["fit_rigid"], ns["xyz_rpy_deg"]
    rng = np.random.default_rng(4)
    for _ in range(20):
        xyz = rng.uniform(-0.8, 0.8, 3)
        rpy = rng.uniform(-170.0, 170.0, 3) * np.array([1.0, 0.5, 1.0])  # pitch within +-85 deg
        truth = pose_from_xyz_rpy(tuple(xyz), tuple(rpy))
        base = rng.uniform(-0.4, 0.4, (8, 3))
        root = base @ truth[:3, :3].T + truth[:3, 3]
        est, res = fit_rigid(base, root)
        assert np.allclose(est, truth, atol=1e-9) and res.max() < 1e-9
        xyz_out, rpy_out = xyz_rpy_deg(est)
        assert np.allclose(pose_from_xyz_rpy(tuple(xyz_out), tuple(rpy_out)), truth, atol=1e-3)
    # noisy touches: millimetre noise gives millimetre residuals, and a mis-touched mark stands out
    root_noisy = root + rng.normal(0.0, 0.001, root.shape)
    root_noisy[3] += 0.02
    _, res = fit_rigid(base, root_noisy)
    assert int(np.argmax(res)) == 3 and res[3] > 0.01
