"""The model file: one JSON document holding a model's arrays, its header and an integrity fingerprint.

More in ``docs/modules.md`` (section ``calibrationless.modelfile``).
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import hashlib
import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibrationless.features import FEATURE_NAMES, FeatureSet, ScalingLimits
from calibrationless.files import write_atomic
from calibrationless.model import LocaliserModel, MLPHead, SigmaCalibration

FORMAT_NAME = "calibrationless-model"
FORMAT_VERSION = 1
KINDS = ("localiser", "reachability")
_DTYPES = {"<f8": np.dtype("<f8"), "<i8": np.dtype("<i8")}


class ModelFileError(ValueError):
    """A model file is missing, corrupt, tampered with, of another version or for another layout."""


@dataclass
class ModelDocument:
    """A decoded model file: its kind, its JSON header and its named arrays."""

    kind: str
    header: dict
    arrays: dict[str, np.ndarray]
    path: str = ""


def _canonical(doc: dict) -> bytes:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _json_default(value):
    # numpy scalars and small arrays may ride along in recipe/meta dictionaries
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"value of type {type(value).__name__} cannot be stored in a model file header")


def _plain(value):
    """JSON-native copy of ``value`` (tuples to lists, numpy scalars to Python numbers)."""
    return json.loads(json.dumps(value, default=_json_default, allow_nan=False))


def encode_document(kind: str, header: dict, arrays: dict[str, np.ndarray]) -> bytes:
    """The bytes of a model file (a JSON document ending in a newline)."""
    if kind not in KINDS:
        raise ValueError(f"model file: unknown kind '{kind}' (known: {', '.join(KINDS)})")
    enc: dict[str, dict] = {}
    for name, arr in arrays.items():
        a = np.asarray(arr)
        if a.dtype.kind == "f":
            a = np.ascontiguousarray(a, dtype="<f8")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"model file: array '{name}' holds NaN or infinite values")
        elif a.dtype.kind in "iub":
            a = np.ascontiguousarray(a, dtype="<i8")
        else:
            raise ValueError(f"model file: array '{name}' has unsupported dtype {a.dtype}")
        enc[name] = {
            "dtype": a.dtype.str,
            "shape": list(a.shape),
            "data": base64.b64encode(a.tobytes()).decode("ascii"),
        }
    try:
        plain_header = _plain(header)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"model file: header cannot be stored ({exc})") from None
    doc = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "kind": kind,
        "header": plain_header,
        "arrays": enc,
    }
    digest = hashlib.sha256(_canonical(doc)).hexdigest()
    # written with the header first and the bulky arrays last, for a reader opening the file
    ordered = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "kind": kind, "sha256": digest,
               "header": plain_header, "arrays": enc}
    return (json.dumps(ordered, indent=1, allow_nan=False) + "\n").encode("utf-8")


def write_document(path: str | os.PathLike, kind: str, header: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write atomically (a temporary file renamed over the target), so a reader never sees half a file."""
    path = Path(path)
    data = encode_document(kind, header, arrays)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, data, fsync=True)
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot write model file ({exc.strerror or exc})") from None
    return path


def decode_document(data: bytes, source: str = "<bytes>", expect_kind: str | None = None) -> ModelDocument:
    """Parse and verify model-file bytes; ``source`` names the file in error messages."""
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ModelFileError(f"{source}: not a model file (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{source}: not a model file (invalid JSON at line {exc.lineno}: {exc.msg})") from None
    except RecursionError:
        raise ModelFileError(f"{source}: not a model file (JSON nested too deeply)") from None
    except ValueError as exc:  # e.g. an integer beyond Python's int/str conversion limit
        raise ModelFileError(f"{source}: not a model file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ModelFileError(f"{source}: not a {FORMAT_NAME} file (format {found!r})")
    version = doc.get("version")
    if version != FORMAT_VERSION:
        raise ModelFileError(f"{source}: model file version {version!r}, this toolkit reads version {FORMAT_VERSION}")
    stored = doc.pop("sha256", None)
    if not isinstance(stored, str):
        raise ModelFileError(f"{source}: no integrity fingerprint (sha256 field missing)")
    try:
        actual = hashlib.sha256(_canonical(doc)).hexdigest()
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{source}: corrupt model file ({exc})") from None
    if actual != stored:
        raise ModelFileError(
            f"{source}: integrity check failed (sha256 {actual[:12]}... != stored {stored[:12]}...): "
            "the file was modified or is corrupt"
        )
    kind = doc.get("kind")
    if kind not in KINDS:
        raise ModelFileError(f"{source}: unknown model kind {kind!r} (known: {', '.join(KINDS)})")
    if expect_kind is not None and kind != expect_kind:
        raise ModelFileError(f"{source}: holds a {kind} model, expected a {expect_kind} model")
    header = doc.get("header")
    if not isinstance(header, dict):
        raise ModelFileError(f"{source}: header missing or not an object")
    raw_arrays = doc.get("arrays")
    if not isinstance(raw_arrays, dict):
        raise ModelFileError(f"{source}: arrays missing or not an object")
    arrays: dict[str, np.ndarray] = {}
    for name, spec in raw_arrays.items():
        arrays[name] = _decode_array(source, name, spec)
    return ModelDocument(kind=kind, header=header, arrays=arrays, path=source)


def _decode_array(source: str, name: str, spec) -> np.ndarray:
    if not isinstance(spec, dict):
        raise ModelFileError(f"{source}: array '{name}' is not an object")
    dt = spec.get("dtype")
    dtype = _DTYPES.get(dt) if isinstance(dt, str) else None  # a list or object is not hashable
    if dtype is None:
        raise ModelFileError(f"{source}: array '{name}' has unsupported dtype {spec.get('dtype')!r}")
    shape = spec.get("shape")
    if not isinstance(shape, list) or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape):
        raise ModelFileError(f"{source}: array '{name}' has a bad shape {shape!r}")
    data = spec.get("data")
    if not isinstance(data, str):
        raise ModelFileError(f"{source}: array '{name}' has no data")
    try:
        raw = base64.b64decode(data.encode("ascii"), validate=True)
    except (binascii.Error, UnicodeEncodeError):
        raise ModelFileError(f"{source}: array '{name}' data is not valid base64") from None
    count = math.prod(shape)
    if len(raw) != count * dtype.itemsize:
        raise ModelFileError(
            f"{source}: array '{name}' holds {len(raw)} bytes, shape {shape} needs {count * dtype.itemsize}"
        )
    arr = np.frombuffer(raw, dtype=dtype).reshape(shape).astype(dtype.newbyteorder("="))
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ModelFileError(f"{source}: array '{name}' holds NaN or infinite values")
    return arr


def read_document(path: str | os.PathLike, expect_kind: str | None = None) -> ModelDocument:
    """Read and verify a model file (never executes anything from it)."""
    p = Path(path)
    if p.is_dir():
        raise ModelFileError(f"{p}: is a folder, expected a model file")
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(f"{p}: missing file") from None
    except OSError as exc:
        raise ModelFileError(f"{p}: cannot read model file ({exc.strerror or exc})") from None
    return decode_document(data, source=str(p), expect_kind=expect_kind)


@contextlib.contextmanager
def model_file_errors(source: str, prefix: str = "") -> Iterator[None]:
    """A ``ValueError`` in the body as one ``ModelFileError`` line naming ``source`` (one that already is passes)."""
    try:
        yield
    except ModelFileError:
        raise
    except ValueError as exc:
        raise ModelFileError(f"{source}: {prefix}{exc}") from None


def require(source: str, header: dict, key: str, kind: type | tuple[type, ...]):
    """A header field of the right JSON type, or a one-line ``ModelFileError``."""
    if key not in header:
        raise ModelFileError(f"{source}: header field '{key}' missing")
    value = header[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        raise ModelFileError(f"{source}: header field '{key}' has the wrong type ({type(value).__name__})")
    return value


# ---------------------------------------------------------------------------------------------
# MLP heads and whole models <-> header + arrays


def encode_heads(prefix: str, heads: list[MLPHead]) -> tuple[list[dict], dict[str, np.ndarray]]:
    """Layout entries (axes, activations, array names) and the arrays for a list of heads."""
    layout: list[dict] = []
    arrays: dict[str, np.ndarray] = {}
    for j, head in enumerate(heads):
        names = []
        for k, (w, b) in enumerate(zip(head.weights, head.biases, strict=True)):
            base = f"{prefix}h{j}.l{k}"
            arrays[base + ".W"] = np.asarray(w, dtype=np.float64)
            arrays[base + ".b"] = np.asarray(b, dtype=np.float64)
            names.append(base)
        layout.append({"axes": [int(a) for a in head.axes], "activations": list(head.activations), "layers": names})
    return layout, arrays


def decode_heads(source: str, layout, arrays: dict[str, np.ndarray], n_outputs: int) -> list[MLPHead]:
    """Rebuild heads from their layout, checking that every layer chains onto the next."""
    if not isinstance(layout, list) or not layout:
        raise ModelFileError(f"{source}: a member has no heads")
    heads = []
    for j, entry in enumerate(layout):
        if not isinstance(entry, dict):
            raise ModelFileError(f"{source}: head {j} is not an object")
        axes, acts, names = entry.get("axes"), entry.get("activations"), entry.get("layers")
        if not (isinstance(axes, list) and isinstance(acts, list) and isinstance(names, list)) or not names:
            raise ModelFileError(f"{source}: head {j} needs lists 'axes', 'activations' and 'layers'")
        if not all(isinstance(a, int) and not isinstance(a, bool) and 0 <= a < n_outputs for a in axes):
            raise ModelFileError(f"{source}: head {j} has bad axes {axes!r}")
        if len(acts) != len(names):
            raise ModelFileError(f"{source}: head {j} has {len(acts)} activations for {len(names)} layers")
        weights, biases = [], []
        for name in names:
            w = arrays.get(f"{name}.W")
            b = arrays.get(f"{name}.b")
            if w is None or b is None:
                raise ModelFileError(f"{source}: arrays of layer '{name}' missing")
            if w.dtype.kind != "f" or w.ndim != 2 or b.ndim != 1 or b.shape[0] != w.shape[1]:
                raise ModelFileError(f"{source}: layer '{name}' has weights {w.shape} and biases {b.shape}")
            if weights and weights[-1].shape[1] != w.shape[0]:
                raise ModelFileError(
                    f"{source}: layer '{name}' takes {w.shape[0]} inputs, the layer before gives {weights[-1].shape[1]}"
                )
            weights.append(w)
            biases.append(b)
        try:
            heads.append(MLPHead(axes=tuple(axes), weights=weights, biases=biases, activations=[str(a) for a in acts]))
        except ValueError as exc:
            raise ModelFileError(f"{source}: head {j}: {exc}") from None
    return heads


def _scaling_from_header(source: str, header: dict) -> ScalingLimits:
    with model_file_errors(source):
        scaling = ScalingLimits.from_dict(require(source, header, "scaling", dict))
    names = require(source, header, "feature_names", list)
    if list(scaling.feature_names) != names:
        raise ModelFileError(f"{source}: the scaling limits and the header name different features")
    if "feature_set" in header:  # files before feature sets were declared hold the names only
        with model_file_errors(source, "header field 'feature_set': "):
            declared = FeatureSet.from_dict(header["feature_set"])
        if list(declared.names) != names:
            raise ModelFileError(f"{source}: the feature set and the header name different features")
        scaling = scaling.select(declared)
    return scaling


def feature_set_header(scaling: ScalingLimits) -> dict:
    """``{'feature_set': ...}`` for a header: the declaration behind the names, where the names have one."""
    try:
        return {"feature_set": scaling.features.to_dict()}
    except ValueError:  # names outside the convention: the names alone describe the features
        return {}


def check_feature_layout(source: str, names: list[str] | tuple[str, ...], expected: tuple[str, ...] | None) -> None:
    """Refuse a model made for another feature vector, naming the difference (``expected`` None: any)."""
    names = tuple(names)
    if expected is None or names == tuple(expected):
        return
    if len(names) != len(expected):
        lacking = [n for n in names if n not in expected]
        extra = [n for n in expected if n not in names]
        diff = "; ".join(part for part in (
            f"the caller lacks {', '.join(lacking[:6])}{' ...' if len(lacking) > 6 else ''}" if lacking else "",
            f"the model was not trained on {', '.join(extra[:6])}{' ...' if len(extra) > 6 else ''}" if extra else "",
        ) if part)
        raise ModelFileError(
            f"{source}: model takes {len(names)} features, the caller's feature vector has {len(expected)}"
            + (f" ({diff})" if diff else "")
        )
    i = next(i for i, (a, b) in enumerate(zip(names, expected, strict=True)) if a != b)
    raise ModelFileError(
        f"{source}: feature layout differs from the caller's (feature {i} is '{names[i]}', expected '{expected[i]}')"
    )


def localiser_document(model: LocaliserModel) -> tuple[dict, dict[str, np.ndarray]]:
    layout = []
    arrays: dict[str, np.ndarray] = {}
    for i, member in enumerate(model.members):
        entries, arrs = encode_heads(f"m{i}.", member)
        layout.append(entries)
        arrays.update(arrs)
    header = {
        "feature_names": list(model.scaling.feature_names),
        **feature_set_header(model.scaling),
        "scaling": model.scaling.to_dict(),
        "input_transform": model.input_transform,
        "recipe": model.recipe,
        "data_fingerprint": model.data_fingerprint,
        "meta": model.meta,
        "members": layout,
    }
    if model.calibration is not None:
        header["uncertainty"] = model.calibration.to_dict()
    return header, arrays


def save_localiser(path: str | os.PathLike, model: LocaliserModel) -> Path:
    header, arrays = localiser_document(model)
    return write_document(path, "localiser", header, arrays)


def localiser_from_document(doc: ModelDocument,
                            expected_features: tuple[str, ...] | None = FEATURE_NAMES) -> LocaliserModel:
    src, h = doc.path, doc.header
    scaling = _scaling_from_header(src, h)
    check_feature_layout(src, scaling.feature_names, expected_features)
    members_layout = require(src, h, "members", list)
    if not members_layout:
        raise ModelFileError(f"{src}: no ensemble members")
    members = [decode_heads(src, m, doc.arrays, 3) for m in members_layout]
    calibration = None
    if "uncertainty" in h:
        with model_file_errors(src, "header field 'uncertainty': "):
            calibration = SigmaCalibration.from_dict(require(src, h, "uncertainty", dict))
    with model_file_errors(src):
        return LocaliserModel(
            members=members,
            scaling=scaling,
            input_transform=require(src, h, "input_transform", str),
            recipe=require(src, h, "recipe", dict),
            data_fingerprint=require(src, h, "data_fingerprint", str),
            meta=require(src, h, "meta", dict),
            calibration=calibration,
        )


def load_localiser(path: str | os.PathLike,
                   expected_features: tuple[str, ...] | None = FEATURE_NAMES) -> LocaliserModel:
    """A localiser model file; ``expected_features``: the caller's feature names (None: the model's own)."""
    return localiser_from_document(read_document(path, expect_kind="localiser"), expected_features)
