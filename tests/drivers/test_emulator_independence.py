"""The emulators are written from the protocol documents: no sim_devices module imports a driver's
codec, units, protocol, control table or configuration, so a byte-level mistake cannot hide on both
sides of the wire."""

from __future__ import annotations

import ast
from pathlib import Path

SIM = Path(__file__).resolve().parents[2] / "sim_devices"
DRIVER_PACKAGES = ("drivers.can_joints", "drivers.katana", "drivers.dynamixel")
PROTOCOL_MODULES = ("codec", "units", "protocol", "control_table", "config")


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.append((node.lineno, node.module))
            out.extend((node.lineno, f"{node.module}.{a.name}") for a in node.names)
        elif isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
    return out


def _forbidden(module: str) -> bool:
    if not module.startswith("drivers."):
        return False
    if any(module == p or module.startswith(p + ".") for p in DRIVER_PACKAGES):
        return True
    return any(part in PROTOCOL_MODULES for part in module.split(".")[1:])


def test_no_emulator_imports_a_driver_codec_or_config():
    bad = [f"{p.relative_to(SIM.parent)}:{line}: {mod}"
           for p in sorted(SIM.rglob("*.py")) for line, mod in _imports(p) if _forbidden(mod)]
    assert not bad, "sim_devices imports driver protocol code:\n" + "\n".join(bad)


def test_the_rule_catches_what_it_should():
    assert _forbidden("drivers.katana.codec")
    assert _forbidden("drivers.can_joints.bus.CanJointsConfig")
    assert _forbidden("drivers.dynamixel")
    assert _forbidden("drivers.camera.config")
    assert not _forbidden("drivers.base.Clock")
    assert not _forbidden("drivers.description")
