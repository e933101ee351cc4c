"""One reproduction per defect the fuzz targets found (``tools/fuzzing/known.py``).

Every test states the contract as it should hold. While a defect is open, its test is marked
``@reproduces(ID)`` (a strict xfail naming the registry entry); once the fix lands, the test passes,
strict xfail turns that into a failure, and both the marker and the registry entry go: the test
stays as a regression test, marked ``@fixed(ID)``. The last test checks that registry and
reproductions stay in step.
"""

from __future__ import annotations

import json
import os
import random
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tools.fuzzing import known

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[0] / "drivers" / "can"))


def xfail(issue_id: str):
    return pytest.mark.xfail(strict=True, reason=f"{issue_id}: {known.by_id(issue_id).summary}")


REPRODUCED = set()
FIXED = set()


def reproduces(issue_id: str):
    """An open defect: the registry holds ``issue_id``, the test fails until the fix lands."""
    REPRODUCED.add(issue_id)
    return xfail(issue_id)


def fixed(issue_id: str):
    """A fixed defect: the registry entry is gone, the reproduction is a regression test."""
    FIXED.add(issue_id)

    def keep(fn):
        return fn

    return keep


# ------------------------------------------------------------------ python-can slcan (PC-1)


@pytest.mark.xfail(strict=True, reason="python-can 4.6.1 slcanBus._read() keeps a byte that is not UTF-8 in its "
                   "buffer: every later recv raises CanOperationError (upstream; JointBus flushes the interface, "
                   "see the next test). Fixed upstream when this passes.")
def test_python_can_slcan_reads_a_good_line_after_a_corrupted_byte():
    import can

    from tools.fuzzing import protocol_fuzz

    wire = protocol_fuzz.Wire()
    bus = can.Bus(interface="slcan", channel=protocol_fuzz.register(wire), bitrate=1_000_000, sleep_after_open=0)
    try:
        wire.rx += b"t11\xff8\r"
        with pytest.raises(can.CanError):
            bus.recv(0)
        wire.rx += b"t1118FFFFFFFF00000100\r"
        msg = bus.recv(0)  # wedged: raises CanOperationError again
        assert msg is not None and msg.arbitration_id == 0x111
    finally:
        bus.shutdown()
        protocol_fuzz.unregister(wire)


@fixed("PC-1")
def test_jointbus_over_slcan_recovers_after_a_corrupted_byte():
    """The adapter sends one byte that is not ASCII (line noise); the driver flushes the interface and
    keeps receiving, without a fault or a reopen."""
    from can_rig import make_rig

    from drivers.base import DeviceState

    rig = make_rig(slcan=True, stale_after_s=0.25, reply_timeout_s=0.05)
    try:
        rig.bus.positions()
        # the emulated adapter's pty: writing to its master side is what the adapter sends the host
        os.write(rig.adapter._master, b"t11\xff8\r")
        deadline = time.monotonic() + 2.0
        while rig.bus.stats["flushes"] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rig.bus.stats["flushes"] == 1
        time.sleep(0.3)  # longer than stale_after_s: the positions are fresh only if frames kept coming
        assert rig.bus.positions()
        assert rig.bus.state is not DeviceState.FAULT and rig.bus.stats["reopened"] == 0
    finally:
        rig.close()


# ------------------------------------------------------------------ Katana (KT-1)


@fixed("KT-1")
def test_katana_reply_after_its_timeout_is_not_taken_for_the_next_answer():
    from tools.fuzzing.wire_katana import KatanaDriver, KatanaDriverCase

    target = KatanaDriver()
    try:
        lo_hi = target.limits
        rng = random.Random(1)
        pose_a = {n: rng.uniform(lo + 1, hi - 1) for n, (lo, hi) in lo_hi.items()}
        pose_b = {n: rng.uniform(lo + 1, hi - 1) for n, (lo, hi) in lo_hi.items()}
        from drivers.base import DeviceTimeout

        # every reply to the first read is lost, the last one comes too late (after the timeout and the
        # drain): it lands in the middle of the next request's exchange, beside that request's own reply
        with pytest.raises(DeviceTimeout):
            target.run(KatanaDriverCase("positions", pose_a, ["drop", "drop", "drop", "late"]))
        assert target.wire.very_late
        # the arm has moved; the next read must return where it is now, or fail
        target.run(KatanaDriverCase("positions", pose_b, ["ok"]))
    finally:
        target.close()


# ------------------------------------------------------------------ datasets (DS-*)


def _dataset(tmp_path: Path) -> Path:
    from tools.fuzzing.files import _small_dataset_folder

    _small_dataset_folder(tmp_path / "ds")
    return tmp_path / "ds"


def _dataset_with_first_id(tmp_path: Path, sample_id: str) -> Path:
    """A small dataset whose first sample's id is ``sample_id``."""
    ds = _dataset(tmp_path)
    lines = (ds / "samples.csv").read_text().splitlines()
    lines[1] = sample_id + lines[1][lines[1].index(","):]
    (ds / "samples.csv").write_text("\n".join(lines) + "\n")
    return ds


@fixed("DS-1")
def test_dataset_folder_not_utf8_is_a_dataset_error(tmp_path):
    from calibrationless.dataset import DatasetError, load_folder, load_original_csv

    ds = _dataset(tmp_path)
    csv = ds / "samples.csv"
    csv.write_bytes(csv.read_bytes() + b"\xff\xfe\n")
    with pytest.raises(DatasetError):
        load_folder(ds)
    orig = tmp_path / "orig.csv"
    orig.write_bytes(b",".join([b"1"] * 24) + b"\n\xe9\n")
    with pytest.raises(DatasetError):
        load_original_csv(orig)


@fixed("DS-2")
def test_meta_json_that_is_not_an_object_is_a_dataset_error(tmp_path):
    from calibrationless.dataset import DatasetError, load_folder

    ds = _dataset(tmp_path)
    (ds / "meta.json").write_text("[]")
    with pytest.raises(DatasetError):
        load_folder(ds)


@fixed("DS-3")
def test_numbers_with_underscores_are_refused(tmp_path):
    from calibrationless.dataset import DatasetError, load_folder

    ds = _dataset(tmp_path)
    lines = (ds / "samples.csv").read_text().splitlines()
    cells = lines[1].split(",")
    cells[3] = "1_0"  # the first feature: Python's float() reads 10.0
    lines[1] = ",".join(cells)
    (ds / "samples.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError):
        load_folder(ds)


@fixed("DS-4")
def test_a_huge_cell_is_a_dataset_error(tmp_path):
    from calibrationless.dataset import DatasetError, load_folder

    ds = _dataset(tmp_path)
    text = (ds / "samples.csv").read_text()
    (ds / "samples.csv").write_text(text + "1" * 140_000 + "\n")
    with pytest.raises(DatasetError):
        load_folder(ds)


@fixed("DS-5")
def test_a_sample_id_beyond_int64_is_a_dataset_error(tmp_path):
    from calibrationless.dataset import DatasetError, load_folder

    ds = _dataset_with_first_id(tmp_path, "9" * 25)
    with pytest.raises(DatasetError):
        load_folder(ds)


@fixed("DS-8")
def test_a_sample_id_of_5000_digits_is_a_dataset_error(tmp_path):
    """Found by the long run: int() of more than 4,300 digits raises a plain ValueError."""
    from calibrationless.dataset import DatasetError, load_folder

    ds = _dataset_with_first_id(tmp_path, "1" * 5000)
    with pytest.raises(DatasetError, match=r"samples.csv:2: field 'sample_id' out of range"):
        load_folder(ds)


@fixed("DS-6")
def test_huge_targets_do_not_share_a_reference_point(tmp_path):
    from calibrationless.dataset import DatasetError, load_original_csv

    rows = []
    for target in ("9" * 25, "8" * 25):
        rows.append(",".join(["100"] * 21 + [target, "0", "0"]))
    path = tmp_path / "orig.csv"
    path.write_text("\n".join(rows) + "\n")
    try:
        with np.errstate(invalid="ignore"):
            ds = load_original_csv(path)
    except DatasetError:
        return  # refused: also fine
    assert ds.rp_id[0] != ds.rp_id[1]


@fixed("DS-7")
def test_meta_json_with_a_5000_digit_integer_is_a_dataset_error(tmp_path):
    from calibrationless.dataset import DatasetError, load_folder

    ds = _dataset(tmp_path)
    (ds / "meta.json").write_text('{"schema_version": 1' + "0" * 5000 + "}")
    with pytest.raises(DatasetError):
        load_folder(ds)


@fixed("MF-2")
def test_model_file_with_a_5000_digit_integer_is_a_model_file_error(tmp_path):
    from calibrationless.modelfile import ModelFileError
    from calibrationless.runtime import Localiser
    from tools.fuzzing.model_files import _model_bytes

    path = tmp_path / "m.json"
    path.write_bytes(_model_bytes().replace(b'"version": 1', b'"version": 1' + b"0" * 5000, 1))
    with pytest.raises(ModelFileError):
        Localiser.load(path)


# ------------------------------------------------------------------ model file (MF-1)


@fixed("MF-1")
def test_model_file_with_a_list_as_dtype_is_a_model_file_error(tmp_path):
    from calibrationless.modelfile import ModelFileError
    from calibrationless.runtime import Localiser
    from tools.fuzzing.model_files import _model_bytes, _resign

    doc = json.loads(_model_bytes())
    name = next(iter(doc["arrays"]))
    doc["arrays"][name]["dtype"] = ["<f8"]
    path = tmp_path / "m.json"
    path.write_bytes(_resign(doc))
    with pytest.raises(ModelFileError):
        Localiser.load(path)


def _resigned_model(tmp_path, edit) -> Path:
    from tools.fuzzing.model_files import _model_bytes, _resign

    doc = json.loads(_model_bytes())
    edit(doc["header"]["scaling"])
    path = tmp_path / "m.json"
    path.write_bytes(_resign(doc))
    return path


@fixed("MF-3")
def test_model_file_with_two_target_axes_is_a_model_file_error(tmp_path):
    from calibrationless.modelfile import ModelFileError
    from calibrationless.runtime import Localiser

    def two_axes(scaling):
        scaling["target_min_m"].pop()
        scaling["target_max_m"].pop()

    with pytest.raises(ModelFileError):
        Localiser.load(_resigned_model(tmp_path, two_axes))


@fixed("MF-4")
def test_model_file_with_absurd_limits_is_refused_or_predicts_finite(tmp_path):
    from calibrationless.modelfile import ModelFileError
    from calibrationless.runtime import Localiser
    from tools.fuzzing.model_files import _probe_features

    def absurd(scaling):
        scaling["target_max_m"][2] = "9" * 5000  # a string: float() reads it as infinity

    try:
        loc = Localiser.load(_resigned_model(tmp_path, absurd))
    except ModelFileError:
        return
    with np.errstate(all="ignore"):
        assert np.all(np.isfinite(loc.predict(_probe_features())))


@fixed("MF-5")
def test_model_file_with_a_limit_span_that_overflows_is_a_model_file_error(tmp_path):
    """Found by the long run: feature_min -1e308 passes as finite, but 2 * (x - min) overflows to infinity."""
    from calibrationless.modelfile import ModelFileError
    from calibrationless.runtime import Localiser

    def huge_span(scaling):
        scaling["feature_min"][17] = -1e308

    with pytest.raises(ModelFileError):
        Localiser.load(_resigned_model(tmp_path, huge_span))


# ------------------------------------------------------------------ profiles (PR-*)


def _profile_text(name: str = "sim") -> str:
    from drivers.profile import builtin_profiles

    return builtin_profiles()[name].read_text()


@fixed("PR-1")
def test_profile_not_utf8_is_a_profile_error(tmp_path):
    from drivers.profile import ProfileError, load_profile

    p = tmp_path / "bad.toml"
    p.write_bytes(_profile_text().encode() + b"\n# \xff\n")
    with pytest.raises(ProfileError):
        load_profile(p)


@fixed("PR-2")
def test_profile_with_a_5000_digit_integer_is_a_profile_error(tmp_path):
    from drivers.profile import ProfileError, parse_profile

    with pytest.raises(ProfileError):
        parse_profile(_profile_text() + "\n[limits.x]\nmin_deg = " + "1" * 5000 + "\n")


@fixed("PR-3")
def test_placer_base_with_infinity_is_a_profile_error(tmp_path):
    from drivers.profile import ProfileError, parse_profile

    text = _profile_text("hardware-example").replace("rpy_deg = [0.0, 0.0, 0.0]", "rpy_deg = [inf, 0.0, 0.0]")
    with pytest.raises(ProfileError):
        parse_profile(text)


@fixed("PR-4")
def test_non_finite_settings_are_refused():
    from drivers.profile import ProfileError, parse_profile

    base = _profile_text("hardware-example")
    for old, new in (("fps = 30.0", "fps = inf"), ("xyz_m = [-0.66, -0.06, -0.10]", "xyz_m = [nan, -0.06, -0.10]")):
        assert old in base
        with pytest.raises(ProfileError):
            p = parse_profile(base.replace(old, new, 1))
            assert np.all(np.isfinite(p.root_T_placer_base))


# ------------------------------------------------------------------ not found by a fuzz target


def test_poll_mode_without_a_lockstep_clock_is_refused_clearly():
    """Poll mode drains the bus on the clock's ticks; a free-running clock has none, and frames drained
    late would be stamped as fresh. Refused when the bus is made, with a message that says so."""
    from can_rig import TEST_JOINTS, new_channel

    from drivers.base import MonotonicClock
    from drivers.can_joints import CanJointsConfig, JointBus

    cfg = CanJointsConfig(joints=dict(TEST_JOINTS), channel=new_channel(), receive="poll", connect_timeout_s=0.05)
    with pytest.raises(ValueError, match=r"receive='poll' needs a lockstep clock with add_listener.*'thread'"):
        JointBus(cfg, MonotonicClock())
    auto = JointBus(CanJointsConfig(joints=dict(TEST_JOINTS), channel=new_channel(), receive="auto"), MonotonicClock())
    assert auto.receive_mode == "thread"


def test_every_known_issue_has_a_reproduction():
    assert {i.id for i in known.ISSUES} == REPRODUCED
    assert not FIXED & REPRODUCED  # a fixed defect leaves the registry
