"""Export a localiser to ONNX: the whole path from the raw features to position and sigma.

More in ``docs/modules.md`` (section ``calibrationless.onnx_export``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibrationless.features import IMAGE_HEIGHT_PX, IMAGE_WIDTH_PX
from calibrationless.model import LocaliserModel, MLPHead
from calibrationless.runtime import STD_DDOF, _affine_fit, _resolve_transform

OPSET = 17


@dataclass
class OnnxExport:
    path: Path
    input_name: str  # "features": the raw features
    n_inputs: int
    outputs: list[str]


def _act_nodes(helper, name: str, x: str, prefix: str, nodes: list) -> str:
    out = f"{prefix}_act"
    if name == "linear":
        return x
    if name == "sigmoid":
        nodes.append(helper.make_node("Sigmoid", [x], [out]))
    elif name == "tanh":
        nodes.append(helper.make_node("Tanh", [x], [out]))
    elif name == "relu":
        nodes.append(helper.make_node("Relu", [x], [out]))
    elif name == "silu":
        nodes.append(helper.make_node("Sigmoid", [x], [f"{prefix}_sig"]))
        nodes.append(helper.make_node("Mul", [x, f"{prefix}_sig"], [out]))
    elif name == "softplus":
        # max(x, 0) + log(1 + exp(-|x|)): stable for large |x|, double-precision operators only
        nodes.append(helper.make_node("Relu", [x], [f"{prefix}_pos"]))
        nodes.append(helper.make_node("Abs", [x], [f"{prefix}_abs"]))
        nodes.append(helper.make_node("Neg", [f"{prefix}_abs"], [f"{prefix}_nabs"]))
        nodes.append(helper.make_node("Exp", [f"{prefix}_nabs"], [f"{prefix}_exp"]))
        nodes.append(helper.make_node("Add", [f"{prefix}_exp", "one"], [f"{prefix}_1p"]))
        nodes.append(helper.make_node("Log", [f"{prefix}_1p"], [f"{prefix}_log"]))
        nodes.append(helper.make_node("Add", [f"{prefix}_pos", f"{prefix}_log"], [out]))
    else:
        raise ValueError(f"ONNX export: activation '{name}' not supported")
    return out


def feature_unit(name: str) -> str:
    """The unit of a raw feature, from its name's suffix."""
    if name.endswith("_px"):
        return "pixel"
    if name.endswith("_deg"):
        return "degree"
    return "1"


class _Graph:
    """Nodes and constant initialisers of the graph being built."""

    def __init__(self) -> None:
        from onnx import helper, numpy_helper

        self.helper, self.numpy_helper = helper, numpy_helper
        self.nodes: list = []
        self.inits: list = []
        self._n = 0

    def const(self, name: str, value, dtype=np.float64) -> str:
        self.inits.append(self.numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def op(self, kind: str, inputs: list[str], out: str | None = None, **attrs) -> str:
        if out is None:
            self._n += 1
            out = f"{kind.lower()}_{self._n}"
        self.nodes.append(self.helper.make_node(kind, inputs, [out], **attrs))
        return out


def _stereo_edge_nodes(g: _Graph, x: str, scaling) -> tuple[str, np.ndarray, np.ndarray]:
    """``calibrationless.transforms.stereo_edge`` as ONNX nodes on (N, F) raw features.

    The transform is affine in the raw features, the four border-corrected centres and the four
    reference box sizes (the larger of the two eyes'), so it returns ``u = [x, centres, refs]``
    (N, 29) and ``(M, c)`` with ``net_input = u @ M + c``; only the correction itself is nodes:
    the four (eye, axis) coordinates at once, one ``Gather`` and one ``Split`` to read them."""
    from calibrationless.transforms import _EDGE_MARGIN_PX, edge_columns, stereo

    i64 = np.int64
    # the columns by the model's feature set (the 21: centres 0, 1, 6, 7; corners 2, 3, 8, 9; sizes 4, 5, 10, 11)
    centre_cols, lo_cols, size_cols, other_size_cols, limit = edge_columns(scaling)
    picked = g.op("Gather", [x, g.const("se_cols", centre_cols + lo_cols + size_cols + other_size_cols, i64)], axis=1)
    centre, lo, size, other = (f"se_{k}" for k in ("centre", "lo", "size", "other"))
    g.nodes.append(g.helper.make_node("Split", [picked, g.const("se_split", [4] * 4, i64)],
                                      [centre, lo, size, other], axis=1))
    ref = g.op("Max", [size, other], "se_ref")
    hi = g.op("Add", [lo, size])
    cut_lo = g.op("LessOrEqual", [lo, g.const("se_margin", _EDGE_MARGIN_PX)])
    cut_hi = g.op("GreaterOrEqual", [hi, g.const("se_hi_limit", limit - _EDGE_MARGIN_PX)])
    half_ref = g.op("Mul", [ref, g.const("se_half", 0.5)])
    # cut on one side only: the box's uncut edge less (or plus) half the reference size
    moved = g.op("Where", [cut_lo, g.op("Sub", [hi, half_ref]), g.op("Add", [lo, half_ref])])
    fixed = g.op("Where", [g.op("Xor", [cut_lo, cut_hi]), moved, centre], "se_fixed_centres")
    u = g.op("Concat", [x, fixed, ref], "se_u", axis=1)
    # on the corrected features the rest is the (affine) stereo transform, plus the missing-size columns
    affine = _affine_fit(stereo, scaling)
    if affine is None:  # stereo is affine by construction
        raise RuntimeError("ONNX export: the stereo transform is not affine")
    a_mat, c_vec = affine  # (21, 23)
    n_raw, n_z = a_mat.shape
    m_mat = np.zeros((n_raw + 8, n_z + 4))
    m_mat[:n_raw, :n_z] = a_mat
    m_mat[centre_cols, :n_z] = 0.0  # the raw centres are replaced by the corrected ones
    m_mat[n_raw : n_raw + 4, :n_z] = a_mat[centre_cols]
    gain = 8.0 / limit  # missing size (ref - size) in eighths of the image
    m_mat[size_cols, n_z + np.arange(4)] = -gain
    m_mat[n_raw + 4 + np.arange(4), n_z + np.arange(4)] = gain
    return u, m_mat, np.concatenate([c_vec, np.zeros(4)])


def _fused_heads(g: _Graph, u: str, m_mat: np.ndarray, c_vec: np.ndarray, heads: list[MLPHead], p: str,
                 half: np.ndarray, centre: np.ndarray, out: str | None = None, out_shape=None) -> str:
    """(N, k) ``u`` -> (N, heads * outputs) in metres, head after head, for heads of one shape.

    The input transform ``u @ M + c`` is folded into the first layer (one ``Gemm`` for every head
    side by side), later layers run as one batched ``MatMul`` over a (heads, out, in) stack, and the
    target unscaling (``half``, ``centre`` per output column) is folded into a linear last layer.
    The layers run transposed, (features, N): the weights are the left operand, so onnxruntime's
    float64 GEMM, which repacks its right operand on every call, repacks the small activations
    instead of every weight matrix (about three times faster for one estimate)."""
    first = heads[0]
    n = len(heads)
    w_cat = np.concatenate([h.weights[0] for h in heads], axis=1)
    w0 = (m_mat @ w_cat).T  # (heads * width, k)
    b0 = (c_vec @ w_cat + np.concatenate([h.biases[0] for h in heads]))[:, None]
    n_layers = len(first.weights)
    fold = first.activations[-1] == "linear"

    def unscaled(w: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h_rows, c_rows = half.reshape(b.shape), centre.reshape(b.shape)
        return w * h_rows, b * h_rows + c_rows

    if n_layers == 1 and fold:
        w0, b0 = unscaled(w0, b0)
    h = g.op("Gemm", [g.const(f"{p}_l0_WT", w0), u, g.const(f"{p}_l0_b", b0)], transB=1)  # (heads * width, N)
    h = _act_nodes(g.helper, first.activations[0], h, f"{p}_l0", g.nodes)
    if n_layers > 1:
        width = first.weights[0].shape[1]
        h = g.op("Reshape", [h, g.const(f"{p}_split", [n, width, -1], np.int64)])  # (heads, width, N)
        for k in range(1, n_layers):
            w = np.stack([hd.weights[k].T for hd in heads])  # (heads, out, in)
            b = np.stack([hd.biases[k] for hd in heads])[:, :, None]
            if k == n_layers - 1 and fold:
                w, b = unscaled(w, b)
            z = g.op("Add", [g.op("MatMul", [g.const(f"{p}_l{k}_WT", w), h]), g.const(f"{p}_l{k}_b", b)])
            h = _act_nodes(g.helper, first.activations[k], z, f"{p}_l{k}", g.nodes)
    h = g.op("Transpose", [h], perm=[2, 0, 1] if n_layers > 1 else [1, 0])  # (N, heads, outputs)
    if not fold:
        shape = (n, -1) if n_layers > 1 else (-1,)
        h = g.op("Add", [g.op("Mul", [h, g.const(f"{p}_half", half.reshape(shape))]),
                         g.const(f"{p}_centre", centre.reshape(shape))])
    if out_shape is None:
        out_shape = [-1, n * first.weights[-1].shape[1]]
    return g.op("Reshape", [h, g.const(f"{p}_join", out_shape, np.int64)], out)


# transforms that are not affine in the raw features, written as ONNX nodes
_PIECEWISE = {"stereo_edge": _stereo_edge_nodes}


def build_onnx(model: LocaliserModel):
    """The ``onnx.ModelProto`` for ``model`` and the name of its input (``features``)."""
    import onnx
    from onnx import TensorProto, helper

    scaling = model.scaling
    fmin, fmax, tmin, tmax = scaling._arrays()
    affine = _affine_fit(_resolve_transform(model.input_transform), scaling)
    n_raw = len(scaling.feature_names)
    g = _Graph()
    const = g.const

    if any(a == "softplus" for m in model.members for h in m for a in h.activations):
        const("one", np.array(1.0))
    outputs = []
    input_name = "features"
    if affine is not None:
        u, (m_mat, c_vec) = input_name, affine
    elif model.input_transform in _PIECEWISE:
        u, m_mat, c_vec = _PIECEWISE[model.input_transform](g, input_name, scaling)
    else:
        raise ValueError(
            f"ONNX export: input transform '{model.input_transform}' is neither affine nor one of "
            f"{', '.join(sorted(_PIECEWISE))}"
        )
    # extrapolation flag: outside the limits, or NaN (fails both comparisons)
    inside = g.op("And", [g.op("GreaterOrEqual", [input_name, const("feature_min", fmin)]),
                          g.op("LessOrEqual", [input_name, const("feature_max", fmax)])])
    all_inside = g.op("ReduceMin", [g.op("Cast", [inside], to=TensorProto.DOUBLE)], axes=[1], keepdims=0)
    g.op("Less", [all_inside, const("half_true", 0.5)], "extrapolated")

    # heads of one shape and activations run fused (see _fused_heads), member by member and axis by
    # axis within a group, so that a model of like heads needs no reordering
    groups: dict[tuple, list[tuple[int, MLPHead]]] = {}
    for i, member in enumerate(model.members):
        for head in sorted(member, key=lambda h: min(h.axes)):
            key = (tuple(w.shape for w in head.weights), tuple(head.activations))
            groups.setdefault(key, []).append((i, head))
    n_members = len(model.members)
    half = 0.5 * (tmax - tmin)
    columns: list[tuple[int, int]] = [(i, int(a)) for heads in groups.values() for i, head in heads for a in head.axes]
    in_order = columns == [(i, a) for i in range(n_members) for a in range(3)]
    members_shape = [-1, n_members, 3] if n_members > 1 else [-1, 3]
    members = "members_m" if n_members > 1 else "position_m"
    head_outputs: list[str] = []
    for gi, heads in enumerate(groups.values()):
        axes = np.array([int(a) for _, head in heads for a in head.axes])
        direct = in_order and len(groups) == 1
        head_outputs.append(_fused_heads(g, u, m_mat, c_vec, [h for _, h in heads], f"g{gi}", half[axes],
                                         (tmin + half)[axes], members if direct else None,
                                         members_shape if direct else None))
    if not (in_order and len(groups) == 1):
        cat = g.op("Concat", head_outputs, axis=1) if len(head_outputs) > 1 else head_outputs[0]
        position = {c: n for n, c in enumerate(columns)}
        perm = np.array([position[(i, a)] for i in range(n_members) for a in range(3)], dtype=np.int64)
        if not in_order:
            cat = g.op("Gather", [cat, const("column_order", perm, np.int64)], axis=1)
        g.op("Reshape", [cat, const("members_shape", members_shape, np.int64)], members)
    outputs.append(helper.make_tensor_value_info("position_m", TensorProto.DOUBLE, ["N", 3]))
    cal = model.calibration
    if n_members > 1:
        g.op("ReduceMean", [members], "position_m", axes=[1], keepdims=0)
        outputs.append(helper.make_tensor_value_info("members_m", TensorProto.DOUBLE, ["N", n_members, 3]))
        # deviations from the mean as one (members, members) centring matrix, then the sum of squares
        centring = np.eye(n_members) - 1.0 / n_members
        dev = g.op("MatMul", [const("centring", centring), members])
        ss = g.op("ReduceSumSquare", [dev], axes=[1], keepdims=0)  # (N, 3)
        div = 1.0 / (n_members - STD_DDOF)
        if cal is None:
            g.op("Sqrt", [g.op("Mul", [ss, const("var_div", div)])], "std_m")
        else:  # one Gemm gives std^2, sigma^2 = (scale * std)^2 + floor^2 and radius^2 / radius_factor^2
            gain = np.zeros((3, 7))
            gain[np.arange(3), np.arange(3)] = div
            gain[np.arange(3), 3 + np.arange(3)] = cal.scale * cal.scale * div
            gain[:, 6] = cal.radius_factor ** 2 * cal.scale * cal.scale * div
            floor2 = cal.floor_m * cal.floor_m
            offset = np.concatenate([np.zeros(3), floor2, [cal.radius_factor ** 2 * floor2.sum()]])
            roots = g.op("Sqrt", [g.op("Gemm", [ss, const("spread_gain", gain), const("spread_offset", offset)])])
            g.nodes.append(helper.make_node("Split", [roots, const("spread_split", [3, 3, 1], np.int64)],
                                            ["std_m", "sigma_m", "radius_col"], axis=1))
            g.op("Reshape", ["radius_col", const("radius_shape", [-1], np.int64)], "radius_m")
        outputs.append(helper.make_tensor_value_info("std_m", TensorProto.DOUBLE, ["N", 3]))
    if cal is not None:
        if n_members == 1:  # a single network: the floor alone, one row per input row
            g.op("Expand", [const("sigma_floor_m", cal.floor_m), g.op("Shape", ["position_m"])], "sigma_m")
            r2 = g.op("MatMul", [g.op("Mul", ["sigma_m", "sigma_m"]),
                                 const("radius_factor2", np.full(3, cal.radius_factor ** 2))])
            g.op("Sqrt", [r2], "radius_m")
        outputs.append(helper.make_tensor_value_info("sigma_m", TensorProto.DOUBLE, ["N", 3]))
        outputs.append(helper.make_tensor_value_info("radius_m", TensorProto.DOUBLE, ["N"]))
    outputs.append(helper.make_tensor_value_info("extrapolated", TensorProto.BOOL, ["N"]))
    graph = helper.make_graph(
        g.nodes,
        "localiser",
        [helper.make_tensor_value_info(input_name, TensorProto.DOUBLE, ["N", n_raw])],
        outputs,
        initializer=g.inits,
    )
    onnx_model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="calibrationless"
    )
    onnx_model.ir_version = 8  # readable by onnxruntime releases from 1.10 on
    for key, value in onnx_metadata(model).items():
        entry = onnx_model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(onnx_model)
    return onnx_model, input_name


def onnx_metadata(model: LocaliserModel) -> dict[str, str]:
    """What a consumer needs to check its input without this toolkit (all values strings; JSON where
    structured)."""
    scaling = model.scaling
    names = list(scaling.feature_names)
    recipe = model.recipe.get("name", "") if isinstance(model.recipe, dict) else ""
    frame = str(model.meta.get("frame", "")) if isinstance(model.meta, dict) else ""
    try:  # the image size the model's feature set declares
        image_size = f"{scaling.features.image_width_px:g}x{scaling.features.image_height_px:g}"
    except ValueError:  # feature names outside the convention: the default cameras
        image_size = f"{IMAGE_WIDTH_PX}x{IMAGE_HEIGHT_PX}"
    meta = {
        "recipe": str(recipe),
        "input_transform": model.input_transform,
        "data_fingerprint": model.data_fingerprint,
        "scaling": scaling.name,
        "feature_names": json.dumps(names),
        "feature_units": json.dumps([feature_unit(n) for n in names]),
        "feature_frames": json.dumps(
            {"*_px": f"image pixels of that eye's camera, origin top left, x right, y down, {image_size}",
             "*_deg": "joint encoder angles of the head and torso, degrees"}
        ),
        "feature_min": json.dumps([float(v) for v in scaling.feature_min]),
        "feature_max": json.dumps([float(v) for v in scaling.feature_max]),
        "output_units": "metres",
        "output_frame": frame or "the frame of the training targets",
        "outputs": json.dumps(
            {"position_m": "(N, 3) x, y, z", "sigma_m": "(N, 3) calibrated per-axis standard error",
             "radius_m": "(N,) sphere holding radius_level of errors", "std_m": "(N, 3) raw ensemble spread",
             "members_m": "(N, members, 3)", "extrapolated": "(N,) a feature outside feature_min/max or NaN"}
        ),
    }
    if model.calibration is not None:
        meta["uncertainty"] = json.dumps(model.calibration.to_dict(), sort_keys=True)
    return meta


def export_onnx(model: LocaliserModel, path: str | os.PathLike) -> OnnxExport:
    """Write ``model`` as an ONNX file."""
    import onnx

    onnx_model, input_name = build_onnx(model)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(onnx_model, str(path))
    return OnnxExport(
        path=path,
        input_name=input_name,
        n_inputs=onnx_model.graph.input[0].type.tensor_type.shape.dim[1].dim_value,
        outputs=[o.name for o in onnx_model.graph.output],
    )
