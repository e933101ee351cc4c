"""Fuzz targets on files: dataset folders, the authors' CSV layout, model files and device profiles.

More in ``docs/modules.md`` (section ``tools.fuzzing.files``).
"""

from __future__ import annotations

import base64
import copy
import hashlib
import json
import math
import random
import re
import shutil
import tempfile
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np

from tools.fuzzing import mutate
from tools.fuzzing.engine import Target, Violation


class _TmpTarget(Target):
    group = "file"

    def __init__(self) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix=f"fuzz-{self.name}-"))

    def close(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


def _write_bytes(path: Path, data: bytes) -> None:
    path.write_bytes(data)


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


class DatasetFolder(_TmpTarget):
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
        _write_bytes(self.case / "samples.csv", csv)
        _write_bytes(self.case / "meta.json", meta)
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


class DatasetOriginal(_TmpTarget):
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

        _write_bytes(self.path, case[0])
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
# model files


def _model_bytes() -> bytes:
    from calibrationless.features import PRESETS
    from calibrationless.model import LocaliserModel, MLPHead
    from calibrationless.modelfile import encode_document, localiser_document

    rng = np.random.default_rng(0)

    def head(axes, sizes, acts):
        ws = [rng.normal(size=(a, b)) * 0.5 for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
        bs = [rng.normal(size=b) * 0.1 for b in sizes[1:]]
        return MLPHead(tuple(axes), ws, bs, list(acts))

    members = [[head([a], [21, 4, 1], ["sigmoid", "linear"]) for a in (2, 0, 1)],
               [head([0, 1, 2], [21, 3, 3], ["tanh", "linear"])]]
    model = LocaliserModel(members=members, scaling=PRESETS["paper"], recipe={"name": "fuzz", "epochs": 1},
                           data_fingerprint="0" * 64, meta={"robot": {"profile": "sim"}})
    header, arrays = localiser_document(model)
    return encode_document("localiser", header, arrays)


def _probe_features():
    from calibrationless.features import PRESETS

    s = PRESETS["paper"]
    lo, hi = np.array(s.feature_min), np.array(s.feature_max)
    return np.stack([lo + 0.3 * (hi - lo), lo + 0.7 * (hi - lo)])


class _ModelTarget(_TmpTarget):
    def __init__(self) -> None:
        super().__init__()
        from calibrationless.modelfile import ModelFileError
        from calibrationless.runtime import Localiser

        self.allowed = (ModelFileError,)
        self.base = _model_bytes()
        self.path = self.tmp / "model.json"
        self.probe = _probe_features()
        _write_bytes(self.path, self.base)
        self.reference = Localiser.load(self.path).predict(self.probe)
        self.base_doc = json.loads(self.base)

    def _load(self, data: bytes):
        from calibrationless.runtime import Localiser

        _write_bytes(self.path, data)
        return Localiser.load(self.path)


class ModelBytes(_ModelTarget):
    name = "model.bytes"
    description = "calibrationless.runtime.Localiser.load on model files with bytes flipped, cut or inserted"

    def generate(self, rng: random.Random) -> tuple[bytes, str]:
        r = rng.random()
        if r < 0.4:
            data, note = mutate.bit_flips(self.base, rng, k=1)
            return data, "single " + note
        if r < 0.9:
            return mutate.mutate_bytes(self.base, rng)
        return rng.choice((b"", b"{}", b"[]", b"\xff\xfe", self.base[: len(self.base) // 2], b"{" * 100000,
                           b"[" * 5000 + b"]" * 5000,
                           self.base.replace(b'"version": 1', b'"version": 1' + b"0" * 5000, 1))), "whole-file edit"

    def run(self, case: tuple[bytes, str]) -> str:
        data, note = case
        loc = self._load(data)
        try:
            same_doc = json.loads(data) == self.base_doc
        except (ValueError, RecursionError):
            same_doc = False
        pred = loc.predict(self.probe)
        if not same_doc:
            raise Violation(f"an edited model file was accepted ({note}); its document differs from the original")
        if not np.array_equal(pred, self.reference):
            raise Violation(f"an edited model file loaded a different model ({note})")
        return "edit invisible after parsing (whitespace, number spelling): same model"


def _resign(doc: dict) -> bytes:
    """The document with a correct sha256 over its canonical form (as an honest writer would make it)."""
    body = {k: v for k, v in doc.items() if k != "sha256"}
    try:
        canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode("utf-8")
        body["sha256"] = hashlib.sha256(canonical).hexdigest()
    except (ValueError, TypeError):
        body["sha256"] = doc.get("sha256", "")
    return (json.dumps(body, sort_keys=True, indent=1) + "\n").encode("utf-8")


_ODD_JSON = (None, True, 0, -1, 1.5, 1e308, -1e308, 2**70, "", "x", "linear", [], {}, [1, 2], {"a": 1}, [[0.0]],
             float("nan"), float("inf"), "9" * 5000)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


def _get(node, path):
    for p in path:
        node = node[p]
    return node


def _mutate_doc(doc: dict, rng: random.Random) -> str:
    paths = [p for p in _paths(doc) if p and p[0] != "sha256"]
    path = rng.choice(paths)
    parent = _get(doc, path[:-1])
    key = path[-1]
    value = parent[key]
    r = rng.random()
    where = "/".join(map(str, path))
    if r < 0.15 and isinstance(parent, dict):
        del parent[key]
        return f"deleted {where}"
    if r < 0.25 and isinstance(parent, list):
        if rng.random() < 0.5 and parent:
            parent.pop(key)
            return f"removed item {where}"
        parent.append(copy.deepcopy(value))
        return f"appended a copy of {where}"
    if isinstance(value, (int, float)) and not isinstance(value, bool) and r < 0.6:
        new = rng.choice((-value, 0, value * 1e6, value + 1, 1e308, -1e308, float("nan"), 2**63, 0.0))
        parent[key] = new
        return f"{where}: {value} -> {new}"
    if isinstance(value, str) and path[-1] == "data" and r < 0.6:
        try:
            raw = base64.b64decode(value)
        except ValueError:  # an earlier edit of this input already broke it
            raw = b""
        if rng.random() < 0.5 and raw:
            raw = raw[: rng.randrange(len(raw))]
        else:
            arr = np.frombuffer(raw, dtype="<f8") if len(raw) % 8 == 0 else np.zeros(0)
            arr = arr.copy()
            if arr.size:
                arr[rng.randrange(arr.size)] = rng.choice((np.nan, np.inf, 1e300, -5.0))
            raw = arr.tobytes()
        parent[key] = base64.b64encode(raw).decode()
        return f"{where}: array data changed"
    if path[-1] == "shape" and isinstance(value, list) and r < 0.7:
        parent[key] = rng.choice(([], [0], [21], [1, 21], list(reversed(value)), value + [1], [-1, 3], [2**40]))
        return f"{where}: {value} -> {parent[key]}"
    new = copy.deepcopy(rng.choice(_ODD_JSON))
    parent[key] = new
    return f"{where}: replaced by {str(new)[:20]!r}"


class NonFinitePrediction(Violation):
    """A model file was accepted, and its localiser answers NaN or infinity for ordinary features."""


class ModelStructure(_ModelTarget):
    name = "model.structure"
    description = "Localiser.load on structurally edited, correctly re-signed model documents"

    def generate(self, rng: random.Random) -> tuple[bytes, str]:
        doc = copy.deepcopy(self.base_doc)
        notes = [_mutate_doc(doc, rng) for _ in range(rng.choice((1, 1, 2, 3)))]
        return _resign(doc), "; ".join(notes)

    def run(self, case: tuple[bytes, str]) -> str:
        data, note = case
        loc = self._load(data)
        try:
            pred = loc.predict(self.probe)
            est = loc.predict_full(self.probe)
        except Exception as exc:
            raise Violation(f"a model file was accepted ({note}) but cannot predict: {type(exc).__name__}: {exc}"
                            ) from None
        if pred.shape != (2, 3) or est.position_m.shape != (2, 3):
            raise Violation(f"accepted ({note}); predictions have shape {pred.shape}")
        if not np.all(np.isfinite(pred)):
            raise NonFinitePrediction(f"accepted ({note}); predicts {pred.tolist()} for features inside its limits")
        return "valid model (an honest writer's edit)"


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


class ProfileToml(_TmpTarget):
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
        _write_bytes(self.path, data)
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
