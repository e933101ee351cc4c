"""Defects the fuzz targets found, each with the change that fixes it.

An entry matches a failure by target, exception type and where it was raised (or its message). The
engine then counts the input as ``known <id>`` instead of a crash, so a run stays readable while the
fix is pending; ``tests/fuzz/test_known_issues.py`` keeps one strict-xfail reproduction per entry, so
the entry must be deleted (and the test un-marked) once the fix lands.
"""

from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class KnownIssue:
    id: str
    targets: tuple[str, ...]  # target names (or prefixes ending in '.')
    exc_types: tuple[str, ...]  # exception class names
    summary: str
    fix: str
    where: str | None = None  # substring of "file:line" of the raising frame
    message: str | None = None  # regex searched in str(exc)
    refused: bool = False  # matches a documented refusal (e.g. a library's error the driver must absorb)

    def matches(self, target: str, exc: BaseException, where: str, refused: bool) -> bool:
        if refused != self.refused:
            return False
        if not any(target == t or (t.endswith(".") and target.startswith(t)) for t in self.targets):
            return False
        if type(exc).__name__ not in self.exc_types:
            return False
        if self.where is not None and self.where not in where:
            return False
        return self.message is None or re.search(self.message, str(exc)) is not None


ISSUES: tuple[KnownIssue, ...] = (
    KnownIssue(
        id="PC-1",
        targets=("slcan.host",),
        exc_types=("SlcanWedged",),
        summary="python-can 4.6.1 slcan: one non-UTF-8 byte from the adapter wedges the receive path for good "
        "(every later recv raises CanOperationError); a JointBus over SLCAN then faults and recover() cannot succeed",
        fix="drivers/can_joints/bus.py JointBus._recover(): if receive errors were counted since the fault "
        "(stats['receive_errors']), shut the python-can bus down and open it again (the can.Bus(...) + Notifier "
        "part of _open()) before waiting for fresh data. Upstream, python-can slcanBus._read(): clear "
        "self._buffer before decoding it, e.g. `string = self._buffer.decode(errors='replace'); "
        "self._buffer.clear()`.",
    ),
    KnownIssue(
        id="KT-1",
        targets=("katana.driver",),
        exc_types=("StaleReply",),
        summary="KatanaArm: a reply that arrives after its request timed out (and after the drain) is taken as "
        "the answer to the next request of the same command: an old value handed back as fresh",
        fix="drivers/katana/arm.py KatanaArm._transact(): after `data = self._ser.read(size)` returned a full "
        "reply, `if self._ser.in_waiting: self.stats.protocol_errors += 1; self._drain(); last = "
        "ProtocolError(f'{self.name}: more bytes than one reply (a late reply?)'); continue` (two replies queued: "
        "ambiguous, resend).",
    ),
    KnownIssue(
        id="DS-1",
        targets=("dataset.folder", "dataset.original"),
        exc_types=("UnicodeDecodeError",),
        summary="load_folder / load_original_csv: a samples.csv, meta.json or CSV that is not UTF-8 raises "
        "UnicodeDecodeError instead of DatasetError",
        fix="calibrationless/dataset/format.py load_folder(): open samples.csv with encoding='utf-8' and wrap the "
        "reader loop in `except UnicodeDecodeError as exc: raise DatasetError(f'{csv_path}:{lineno}: not UTF-8 "
        "text (byte {exc.start} of the line)') from None`; read meta.json with read_text(encoding='utf-8') inside "
        "the same handler (also in DatasetWriter.resume()). calibrationless/dataset/original.py "
        "load_original_csv(): the same around its reader loop.",
    ),
    KnownIssue(
        id="DS-2",
        targets=("dataset.folder",),
        exc_types=("AttributeError",),
        where="calibrationless/dataset/format.py",
        summary="load_folder: a meta.json holding valid JSON that is not an object ([], 1, \"x\", null) raises "
        "AttributeError",
        fix="calibrationless/dataset/format.py load_folder() (and DatasetWriter.resume()), after json.loads: "
        "`if not isinstance(meta, dict): raise DatasetError(f'{meta_path}: expected a JSON object, got "
        "{type(meta).__name__}')`.",
    ),
    KnownIssue(
        id="DS-3",
        targets=("dataset.folder", "dataset.original"),
        exc_types=("LenientNumber",),
        summary="load_folder / load_original_csv read cells such as '1_0' (as 10) or non-ASCII digits as numbers "
        "(Python's float()/int() accept them; a CSV of numbers should not)",
        fix="calibrationless/dataset/format.py _parse_float() and the int() of sample_id / rp_id, and the "
        "float(text) of original.py: match the text against "
        "re.compile(r'\\s*[+-]?(\\d+(\\.\\d*)?|\\.\\d+)([eE][+-]?\\d+)?\\s*') (for ints r'\\s*[+-]?\\d+\\s*') with "
        "fullmatch before converting; else DatasetError naming file, line and field.",
    ),
    KnownIssue(
        id="DS-4",
        targets=("dataset.folder", "dataset.original"),
        exc_types=("Error",),
        message="field larger than field limit",
        summary="load_folder / load_original_csv: a cell longer than 131,072 characters raises _csv.Error",
        fix="calibrationless/dataset/format.py and original.py: `except csv.Error as exc: raise "
        "DatasetError(f'{path}:{reader.line_num}: {exc}') from None` around the reader loop.",
    ),
    KnownIssue(
        id="DS-5",
        targets=("dataset.folder",),
        exc_types=("OverflowError",),
        where="calibrationless/dataset/format.py",
        summary="load_folder: a sample_id or rp_id beyond the int64 range raises OverflowError",
        fix="calibrationless/dataset/format.py load_folder(): after int(...) of sample_id / rp_id, `if not "
        "-2**63 <= v < 2**63: raise DatasetError(f'{csv_path}:{lineno}: field sample_id/rp_id out of range')`.",
    ),
    KnownIssue(
        id="DS-6",
        targets=("dataset.original",),
        exc_types=("MergedReferencePoints",),
        summary="load_original_csv: targets too large for rp_ids_from_targets' int64 keys (|x| > 9.2e12 m, e.g. a "
        "cell of 25 nines) all get the same key, so different targets share one reference-point id",
        fix="calibrationless/dataset/original.py load_original_csv(): refuse physically impossible targets, e.g. "
        "`if abs(v) > 1e6 and col >= 21: raise DatasetError(f'{path}:{lineno}: column {col} target {v} mm is out "
        "of range')`; and in calibrationless/dataset/splits.py rp_ids_from_targets(): raise ValueError when "
        "`not np.all(np.abs(targets_m) / tol_m < 2**62)`.",
    ),
    KnownIssue(
        id="DS-7",
        targets=("dataset.folder",),
        exc_types=("ValueError",),
        where="json/decoder.py",
        summary="load_folder: a meta.json holding an integer of more than 4,300 digits makes json raise a plain "
        "ValueError (Python's int/str conversion limit), not DatasetError",
        fix="calibrationless/dataset/format.py load_folder() and DatasetWriter.resume(): catch ValueError (the "
        "parent of json.JSONDecodeError) around json.loads: `except ValueError as exc: raise "
        "DatasetError(f'{meta_path}: not valid JSON ({exc})') from None`.",
    ),
    KnownIssue(
        id="MF-2",
        targets=("model.bytes", "model.structure"),
        exc_types=("ValueError",),
        where="json/decoder.py",
        summary="model file: an integer of more than 4,300 digits makes json raise a plain ValueError (Python's "
        "int/str conversion limit), which escapes decode_document instead of ModelFileError",
        fix="calibrationless/modelfile.py decode_document(): after the JSONDecodeError handler add `except "
        "ValueError as exc: raise ModelFileError(f'{source}: not a model file ({exc})') from None`.",
    ),
    KnownIssue(
        id="MF-1",
        targets=("model.structure",),
        exc_types=("TypeError",),
        where="calibrationless/modelfile.py",
        summary="model file: an array whose 'dtype' is a list or an object (unhashable) raises TypeError in "
        "_decode_array instead of ModelFileError",
        fix="calibrationless/modelfile.py _decode_array(): `dt = spec.get('dtype'); dtype = _DTYPES.get(dt) if "
        "isinstance(dt, str) else None`.",
    ),
    KnownIssue(
        id="MF-3",
        targets=("model.structure",),
        exc_types=("IndexError",),
        where="calibrationless/runtime.py",
        summary="model file: scaling limits with two target axes instead of three (target_min_m/target_max_m of "
        "length 2) pass the loader and make Localiser() fail with IndexError",
        fix="calibrationless/features.py ScalingLimits.__post_init__(): `if len(self.target_min_m) != 3 or "
        "len(self.target_max_m) != 3: raise ValueError(f\"scaling '{self.name}': need 3 target limits\")` (the "
        "loader turns that ValueError into ModelFileError).",
    ),
    KnownIssue(
        id="MF-4",
        targets=("model.structure",),
        exc_types=("NonFinitePrediction",),
        summary="model file: scaling limits that are strings or not finite load (ScalingLimits.from_dict applies "
        "float() to anything: a string of 5,000 nines becomes infinity), and the localiser answers NaN",
        fix="calibrationless/features.py ScalingLimits.from_dict(): accept only numbers (`isinstance(v, (int, "
        "float)) and not isinstance(v, bool)`) and ScalingLimits.__post_init__(): `if not all(math.isfinite(v) for "
        "v in (*self.feature_min, *self.feature_max, *self.target_min_m, *self.target_max_m)): raise "
        "ValueError(f\"scaling '{self.name}': limits must be finite numbers\")`; the loader reports ModelFileError.",
    ),
    KnownIssue(
        id="PR-1",
        targets=("profile.toml",),
        exc_types=("UnicodeDecodeError",),
        summary="load_profile: a profile file that is not UTF-8 raises UnicodeDecodeError instead of ProfileError",
        fix="drivers/profile.py load_profile(): `except UnicodeDecodeError as exc: raise ProfileError(f'{label}: "
        "not UTF-8 text (byte {exc.start})') from None` next to the OSError handler.",
    ),
    KnownIssue(
        id="PR-2",
        targets=("profile.toml",),
        exc_types=("ValueError",),
        where="tomllib/_re.py",
        summary="load_profile: an integer of more than 4,300 digits makes tomllib raise a plain ValueError "
        "(Python's int/str conversion limit), which escapes parse_profile",
        fix="drivers/profile.py parse_profile(): `except (tomllib.TOMLDecodeError, ValueError) as exc: raise "
        "ProfileError(f'{label}: {exc}') from None`.",
    ),
    KnownIssue(
        id="PR-3",
        targets=("profile.toml",),
        exc_types=("ValueError",),
        where="drivers/profile.py",
        message="math domain error",
        summary="load_profile: [placer_base] rpy_deg holding inf raises 'math domain error' (ValueError); nan is "
        "accepted into root_T_placer_base",
        fix="drivers/profile.py _placer_base(), after convert_value: `if not all(math.isfinite(v) for v in (*xyz, "
        "*rpy)): raise ProfileError(f'{where} xyz_m, rpy_deg: expected finite numbers, got {list(xyz)}, "
        "{list(rpy)}')`.",
    ),
    KnownIssue(
        id="PR-4",
        targets=("profile.toml",),
        exc_types=("NonFiniteSetting",),
        summary="load_profile accepts non-finite numbers in device settings (e.g. [cameras.*] fps = inf, "
        "[placer_base] xyz_m = [nan, ...])",
        fix="drivers/profile.py convert_value(), branch `tp is float`: refuse non-finite values "
        "(`if not math.isfinite(value): raise ValueError(f'{path}: expected a finite number, got {value}')`), "
        "which covers every table mapped by from_table and [placer_base]; drivers/camera/config.py "
        "CameraConfig.validate(): `if not (math.isfinite(self.fps) and self.fps > 0)`.",
    ),
)


def match(target: str, exc: BaseException, where: str, refused: bool = False) -> KnownIssue | None:
    for issue in ISSUES:
        if issue.matches(target, exc, where, refused):
            return issue
    return None


def by_id(issue_id: str) -> KnownIssue:
    for issue in ISSUES:
        if issue.id == issue_id:
            return issue
    raise KeyError(issue_id)
