"""Fuzz targets on files: dataset folders, the authors' CSV layout, model files and device profiles.

More in ``docs/modules.md`` (section ``tools.fuzzing.files``).
"""

from __future__ import annotations

import math
import random
import re
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np

from tools.fuzzing import mutate
from tools.fuzzing.engine import FileTarget, Violation, write_bytes
from tools.fuzzing.model_files import ModelBytes, ModelStructure

# ---------------------------------------------------------------------------------------------
# datasets


def _small_dataset_folder(folder: Path, n: int = 6, seed: int = 0) -> None:
    from calibrationless.dataset import DatasetWriter
    from calibrationless.features import FEATURE_NAMES, TARGET_NAMES

    rng = random.Random(seed)
    with DatasetWriter.create(folder, {"frame": "root", "source": "fuzz"}, ("skew_s", "encoder_age_s")) as w:
        for i in range(n):
            row = {"rp_id": i // 2, "t_s": 0.5 * i, "reachable": rng.choice((0, 1, None)),
                   "skew_s": rng.uniform(0, 0.004), "encoder_age_s": rng.uniform(0, 0.02)}
            row.update({f: rng.uniform(-20.0, 400.0) for f in FEATURE_NAMES})
            row.update({t: rng.uniform(-0.8, 0.6) for t in TARGET_NAMES})
            w.append(row)


def _mutate_file_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    r = rng.random()
    if r < 0.55:
        text, note = mutate.mutate_text(data.decode("utf-8", "surrogateescape"), rng)
        return text.encode("utf-8", "surrogateescape"), note
    if r < 0.95:
        return mutate.mutate_bytes(data, rng)
    k = data.find(b"\n") + 1
    return rng.choice((b"", b"\xef\xbb\xbf" + data, data.replace(b"\n", b"\r\n"), data + b"\x00", b"\x00" * 10,
                       data[:k] + b"1" * 140_000 + b"\n" + data[k:])), "whole-file edit"


_STRICT_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")


def _check_dataset(ds, n_min: int = 1) -> None:
    n = len(ds)
    if n < n_min:
        raise Violation(f"loaded an empty dataset ({n} rows)")
    if ds.features.shape != (n, 21) or ds.targets_m.shape != (n, 3):
        raise Violation(f"shapes {ds.features.shape}, {ds.targets_m.shape} for {n} rows")
    if not (np.all(np.isfinite(ds.features)) and np.all(np.isfinite(ds.targets_m))):
        raise Violation("a feature or target is not finite")
    for name in ("rp_id", "sample_id", "t_s", "reachable"):
        if getattr(ds, name).shape != (n,):
            raise Violation(f"{name} has shape {getattr(ds, name).shape} for {n} rows")
    reach = ds.reachable[~np.isnan(ds.reachable)]
    if not np.all((reach == 0) | (reach == 1)):
        raise Violation(f"reachable holds {sorted(set(reach.tolist()))}")


class DatasetFolder(FileTarget):
    name = "dataset.folder"
    description = "calibrationless.dataset.load_folder on mutated samples.csv / meta.json"

    def __init__(self) -> None:
        super().__init__()
        from calibrationless.dataset import DatasetError

        self.allowed = (DatasetError,)
        base = self.tmp / "base"
        _small_dataset_folder(base)
        self.csv = (base / "samples.csv").read_bytes()
        self.meta = (base / "meta.json").read_bytes()
        self.case = self.tmp / "case"
        self.case.mkdir()

    def generate(self, rng: random.Random) -> tuple[bytes, bytes, str]:
        if rng.random() < 0.8:
            csv, note = _mutate_file_bytes(self.csv, rng)
            return csv, self.meta, "samples.csv: " + note
        if rng.random() < 0.2:
            meta = rng.choice((b"[]", b"1", b'"x"', b"null", b'{"schema_version": "1"}', b"{}"))
            return self.csv, meta, f"meta.json = {meta!r}"
        meta, note = _mutate_file_bytes(self.meta, rng)
        return self.csv, meta, "meta.json: " + note

    def run(self, case: tuple[bytes, bytes, str]) -> str:
        from calibrationless.dataset import load_folder

        csv, meta, _ = case
        write_bytes(self.case / "samples.csv", csv)
        write_bytes(self.case / "meta.json", meta)
        ds = load_folder(self.case)
        _check_dataset(ds)
        if np.unique(ds.sample_id).size != len(ds):
            raise Violation("duplicate sample ids accepted")
        lax = _lenient_numbers(csv)
        if lax:
            raise LenientNumber(f"samples.csv cell {lax!r} is not a decimal number but was read as one")
        return f"{len(ds)} rows"


class MergedReferencePoints(Violation):
    """Samples with different targets were given the same reference-point id."""


class LenientNumber(Violation):
    """A cell that is not a plain decimal number (e.g. '1_0', a non-ASCII digit) was read as a number."""


def _lenient_numbers(data: bytes) -> str | None:
    """The first numeric-looking cell Python's float()/int() accept but a CSV reader should not."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return None
    for line in text.splitlines()[1:]:
        for cell in line.split(","):
            c = cell.strip()
            if not c or _STRICT_NUMBER.match(c):
                continue
            try:
                float(c)
            except ValueError:
                continue
            if c.lower().lstrip("+-") in ("nan", "inf", "infinity"):
                continue  # read, then refused as not finite (or NaN kept for an unknown diagnostic)
            return c
    return None


def _original_csv_text(rng: random.Random, n: int = 8) -> bytes:
    rows = []
    def image() -> list[float]:
        # a box inside the 640x480 image and its centre, in the file's column order
        w, h = rng.uniform(10, 80), rng.uniform(10, 60)
        x, y = rng.uniform(0, 640 - w), rng.uniform(0, 480 - h)
        return [x, y, w, h, x + w / 2, y + h / 2]

    for _ in range(n):
        left, right = image(), image()
        joints = [rng.uniform(-8, 8) for _ in range(9)]  # inside every joint range with its margin
        target = [rng.uniform(-600, 600) for _ in range(3)]
        rows.append(",".join(f"{v:.4f}" for v in left + right + joints + target))
    return ("\n".join(rows) + "\n").encode()


class DatasetOriginal(FileTarget):
    name = "dataset.original"
    description = "calibrationless.dataset.load_original_csv on a mutated 24-column CSV"

    def __init__(self) -> None:
        super().__init__()
        from calibrationless.dataset import DatasetError

        self.allowed = (DatasetError,)
        self.base = _original_csv_text(random.Random(0))
        self.path = self.tmp / "thingtolearn.csv"

    def generate(self, rng: random.Random) -> tuple[bytes, str]:
        return _mutate_file_bytes(self.base, rng)

    def run(self, case: tuple[bytes, str]) -> str:
        from calibrationless.dataset import load_original_csv

        write_bytes(self.path, case[0])
        with np.errstate(invalid="ignore"):
            ds = load_original_csv(self.path)
        _check_dataset(ds)
        for rp in np.unique(ds.rp_id):  # one reference point id = one target
            t = ds.targets_m[ds.rp_id == rp]
            if np.ptp(t, axis=0).max() > 1e-5:
                raise MergedReferencePoints(f"samples {np.flatnonzero(ds.rp_id == rp).tolist()} share reference point "
                                            f"{rp} with targets {t.min(axis=0).tolist()} .. {t.max(axis=0).tolist()}")
        lax = _lenient_numbers(b"\n" + case[0])
        if lax:
            raise LenientNumber(f"cell {lax!r} is not a decimal number but was read as one")
        return f"{len(ds)} rows"


# ---------------------------------------------------------------------------------------------
# profiles


_VALUE_LINE = re.compile(r"^(\s*[A-Za-z0-9_.\"-]+\s*=\s*)(.+?)(\s*#.*)?$")


def _mutate_toml(text: str, rng: random.Random) -> tuple[str, str]:
    lines = text.split("\n")
    r = rng.random()
    if r < 0.45:
        idx = [i for i, ln in enumerate(lines) if _VALUE_LINE.match(ln) and not ln.lstrip().startswith("#")]
        if not idx:
            return mutate.mutate_lines(text, rng)
        i = rng.choice(idx)
        m = _VALUE_LINE.match(lines[i])
        value = rng.choice(mutate.ODD_TOML_VALUES)
        if m.group(2).startswith("{") and rng.random() < 0.6:  # inside an inline table: one field
            inner = re.sub(r"=\s*[^,}]+", lambda _m: f"= {value}", m.group(2), count=1)
            lines[i] = m.group(1) + inner
        else:
            lines[i] = m.group(1) + value
        return "\n".join(lines), f"line {i + 1}: value -> {value[:30]}"
    if r < 0.55:
        i = rng.randrange(len(lines) + 1)
        new = rng.choice(("unknown_key = 1", "[unknown]", "[joints.extra]", "type = \"nope\"", "[limits.ghost]",
                          "[[joints.head]]", "port = 5", "[sim.faults.nope]", "x = ", "[placer_base]"))
        lines.insert(i, new)
        return "\n".join(lines), f"insert {new!r} at line {i + 1}"
    if r < 0.75:
        return mutate.mutate_lines(text, rng)
    data, note = mutate.mutate_bytes(text.encode("utf-8", "surrogateescape"), rng)
    return data.decode("utf-8", "surrogateescape"), note


def _non_finite(obj, path="", depth=0) -> str | None:
    """The path of the first NaN / infinite float inside ``obj`` (dataclasses, dicts, lists)."""
    if depth > 8:
        return None
    if isinstance(obj, float):
        return None if math.isfinite(obj) else path
    if isinstance(obj, np.ndarray) and obj.dtype.kind == "f":
        return None if np.all(np.isfinite(obj)) else path
    if is_dataclass(obj) and not isinstance(obj, type):
        for f in fields(obj):
            hit = _non_finite(getattr(obj, f.name), f"{path}.{f.name}", depth + 1)
            if hit:
                return hit
    elif isinstance(obj, dict):
        for k, v in obj.items():
            hit = _non_finite(v, f"{path}.{k}", depth + 1)
            if hit:
                return hit
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            hit = _non_finite(v, f"{path}[{i}]", depth + 1)
            if hit:
                return hit
    return None


class NonFiniteSetting(Violation):
    """A profile value that is NaN or infinite was accepted."""


class ProfileToml(FileTarget):
    name = "profile.toml"
    description = "drivers.profile.load_profile on mutated built-in profiles"

    def __init__(self) -> None:
        super().__init__()
        from drivers.profile import ProfileError, builtin_profiles

        self.allowed = (ProfileError,)
        self.bases = {name: path.read_text() for name, path in builtin_profiles().items()}
        self.path = self.tmp / "case.toml"

    def generate(self, rng: random.Random) -> tuple[str, bytes, str]:
        name = rng.choice(sorted(self.bases))
        text = self.bases[name]
        notes = []
        for _ in range(rng.choice((1, 1, 1, 2))):
            text, note = _mutate_toml(text, rng)
            notes.append(note)
        return name, text.encode("utf-8", "surrogateescape"), "; ".join(notes)

    def run(self, case: tuple[str, bytes, str]) -> str:
        from drivers.profile import load_profile

        base, data, note = case
        write_bytes(self.path, data)
        p = load_profile(self.path)
        hit = _non_finite(p.limits, "limits") or _non_finite(p.root_T_placer_base, "placer_base")
        if hit is None:
            for s in p.sections():
                hit = _non_finite(s.config(None), f"[{s.section}]")
                if hit:
                    break
        # [sim] is handed to the simulated host as is (the host validates it when it starts)
        if hit is None and p.stereo is not None:
            hit = _non_finite(p.stereo, "[stereo]")
        if hit:
            raise NonFiniteSetting(f"{base}: accepted a non-finite value at {hit} ({note})")
        return f"valid {base} variant"


TARGETS = (DatasetFolder, DatasetOriginal, ModelBytes, ModelStructure, ProfileToml)
