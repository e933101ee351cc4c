"""Fuzz targets on model files: the raw bytes of a model file and the structure of its JSON document.

More in ``docs/modules.md`` (section ``tools.fuzzing.files``).
"""

from __future__ import annotations

import base64
import copy
import hashlib
import json
import random

import numpy as np

from tools.fuzzing import mutate
from tools.fuzzing.engine import FileTarget, Violation, write_bytes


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


class _ModelTarget(FileTarget):
    def __init__(self) -> None:
        super().__init__()
        from calibrationless.modelfile import ModelFileError
        from calibrationless.runtime import Localiser

        self.allowed = (ModelFileError,)
        self.base = _model_bytes()
        self.path = self.tmp / "model.json"
        self.probe = _probe_features()
        write_bytes(self.path, self.base)
        self.reference = Localiser.load(self.path).predict(self.probe)
        self.base_doc = json.loads(self.base)

    def _load(self, data: bytes):
        from calibrationless.runtime import Localiser

        write_bytes(self.path, data)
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
