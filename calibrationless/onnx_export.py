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


def _stereo_edge_nodes(g: _Graph, x: str, scaling) -> str:
    """``calibrationless.transforms.stereo_edge`` as ONNX nodes: (N, 21) raw -> (N, 27)."""
    from calibrationless.transforms import _EDGE_MARGIN_PX, stereo

    i64 = np.int64
    boxes = g.op("Slice", [x, g.const("se_b0", [0], i64), g.const("se_b1", [12], i64), g.const("se_ax1", [1], i64)])
    boxes = g.op("Reshape", [boxes, g.const("se_shape", [-1, 2, 6], i64)], "se_boxes")  # (N, eye, field)

    def field(k: int) -> str:
        return g.op("Gather", [boxes, g.const(f"se_f{k}", k, i64)], f"se_field{k}", axis=2)  # (N, 2)

    other = g.const("se_other_eye", [1, 0], i64)
    margin = g.const("se_margin", _EDGE_MARGIN_PX)
    half = g.const("se_half", 0.5)
    fixed_centres, missing = [], []
    for k, (lo_k, size_k, limit) in enumerate(((2, 4, IMAGE_WIDTH_PX), (3, 5, IMAGE_HEIGHT_PX))):
        centre, lo, size = field(k), field(lo_k), field(size_k)
        ref = g.op("Max", [size, g.op("Gather", [size, other], axis=1)])  # the larger of the two eyes' boxes
        hi = g.op("Add", [lo, size])
        cut_lo = g.op("LessOrEqual", [lo, margin])
        cut_hi = g.op("GreaterOrEqual", [hi, g.const(f"se_hi_limit{k}", limit - _EDGE_MARGIN_PX)])
        only_lo = g.op("And", [cut_lo, g.op("Not", [cut_hi])])
        only_hi = g.op("And", [cut_hi, g.op("Not", [cut_lo])])
        half_ref = g.op("Mul", [ref, half])
        c = g.op("Where", [only_lo, g.op("Sub", [hi, half_ref]), centre])
        c = g.op("Where", [only_hi, g.op("Add", [lo, half_ref]), c])
        fixed_centres.append(g.op("Unsqueeze", [c, g.const(f"se_ax2_{k}", [2], i64)]))
        gain = g.const(f"se_missing_gain{k}", 8.0 / limit)
        cut = g.op("Mul", [g.op("Sub", [ref, size]), gain])
        missing.append(g.op("Unsqueeze", [cut, g.const(f"se_ax2m{k}", [2], i64)]))
    rest = g.op("Slice", [boxes, g.const("se_r0", [2], i64), g.const("se_r1", [6], i64), g.const("se_ax2", [2], i64)])
    fixed_boxes = g.op("Concat", [*fixed_centres, rest], axis=2)
    fixed_boxes = g.op("Reshape", [fixed_boxes, g.const("se_shape12", [-1, 12], i64)])
    joints = g.op("Slice", [x, g.const("se_j0", [12], i64), g.const("se_j1", [21], i64), g.const("se_axj", [1], i64)])
    fixed = g.op("Concat", [fixed_boxes, joints], "se_fixed", axis=1)
    # on the corrected features the rest is the (affine) stereo transform
    affine = _affine_fit(stereo, scaling)
    if affine is None:  # stereo is affine by construction
        raise RuntimeError("ONNX export: the stereo transform is not affine")
    a_mat, c_vec = affine
    z = g.op("Add", [g.op("MatMul", [fixed, g.const("se_stereo_A", a_mat)]), g.const("se_stereo_c", c_vec)])
    miss = g.op("Concat", missing, axis=2)  # (N, eye, [w, h])
    miss = g.op("Reshape", [miss, g.const("se_shape4", [-1, 4], i64)])
    return g.op("Concat", [z, miss], "net_input", axis=1)


def _fused_heads(g: _Graph, heads: list[tuple[int, MLPHead]], p: str) -> str:
    """(N, n_in) ``net_input`` -> (N, heads * outputs), head after head, for heads of one shape."""
    helper = g.helper
    first = heads[0][1]
    n = len(heads)
    w0 = np.concatenate([h.weights[0] for _, h in heads], axis=1)
    b0 = np.concatenate([h.biases[0] for _, h in heads])
    z = g.op("Add", [g.op("MatMul", ["net_input", g.const(f"{p}_l0_W", w0)]), g.const(f"{p}_l0_b", b0)])
    h = _act_nodes(helper, first.activations[0], z, f"{p}_l0", g.nodes)
    if len(first.weights) == 1:
        return h
    width = first.weights[0].shape[1]
    h = g.op("Reshape", [h, g.const(f"{p}_split", [-1, n, width], np.int64)])
    h = g.op("Transpose", [h], perm=[1, 0, 2])  # (heads, N, width)
    for k in range(1, len(first.weights)):
        w = np.stack([hd.weights[k] for _, hd in heads])
        b = np.stack([hd.biases[k] for _, hd in heads])[:, None, :]
        z = g.op("Add", [g.op("MatMul", [h, g.const(f"{p}_l{k}_W", w)]), g.const(f"{p}_l{k}_b", b)])
        h = _act_nodes(helper, first.activations[k], z, f"{p}_l{k}", g.nodes)
    h = g.op("Transpose", [h], perm=[1, 0, 2])  # (N, heads, outputs)
    return g.op("Reshape", [h, g.const(f"{p}_join", [-1, n * first.weights[-1].shape[1]], np.int64)])


# transforms that are not affine in the raw features, written as ONNX nodes
_PIECEWISE = {"stereo_edge": _stereo_edge_nodes}


def build_onnx(model: LocaliserModel):
    """The ``onnx.ModelProto`` for ``model`` and the name of its input (``features``)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    scaling = model.scaling
    fmin, fmax, tmin, tmax = scaling._arrays()
    affine = _affine_fit(_resolve_transform(model.input_transform), scaling)
    n_raw = len(scaling.feature_names)
    g = _Graph()
    nodes, inits, const = g.nodes, g.inits, g.const

    if any(a == "softplus" for m in model.members for h in m for a in h.activations):
        const("one", np.array(1.0))
    outputs = []
    input_name = "features"
    if affine is not None:
        a_mat, c_vec = affine
        if a_mat.shape[0] == a_mat.shape[1] and np.array_equal(a_mat, np.diag(np.diag(a_mat))):
            nodes.append(helper.make_node("Mul", [input_name, const("scale_gain", np.diag(a_mat))], ["scaled_mul"]))
        else:
            nodes.append(helper.make_node("MatMul", [input_name, const("scale_matrix", a_mat)], ["scaled_mul"]))
        nodes.append(helper.make_node("Add", ["scaled_mul", const("scale_offset", c_vec)], ["net_input"]))
    elif model.input_transform in _PIECEWISE:
        _PIECEWISE[model.input_transform](g, input_name, scaling)
    else:
        raise ValueError(
            f"ONNX export: input transform '{model.input_transform}' is neither affine nor one of "
            f"{', '.join(sorted(_PIECEWISE))}"
        )
    # extrapolation flag: outside the limits, or NaN (fails both comparisons)
    nodes.append(helper.make_node("GreaterOrEqual", [input_name, const("feature_min", fmin)], ["ge_min"]))
    nodes.append(helper.make_node("LessOrEqual", [input_name, const("feature_max", fmax)], ["le_max"]))
    nodes.append(helper.make_node("And", ["ge_min", "le_max"], ["inside"]))
    nodes.append(helper.make_node("Not", ["inside"], ["outside"]))
    nodes.append(helper.make_node("Cast", ["outside"], ["outside_i"], to=TensorProto.INT32))
    nodes.append(helper.make_node("ReduceMax", ["outside_i"], ["any_outside"], axes=[1], keepdims=0))
    nodes.append(helper.make_node("Cast", ["any_outside"], ["extrapolated"], to=TensorProto.BOOL))

    # heads of one shape and activations run fused: their first layers side by side as one MatMul,
    # later layers as one batched MatMul over a (heads, in, out) stack; outputs concatenated, then
    # reordered to (member, axis)
    groups: dict[tuple, list[tuple[int, MLPHead]]] = {}
    for i, member in enumerate(model.members):
        for head in member:
            key = (tuple(w.shape for w in head.weights), tuple(head.activations))
            groups.setdefault(key, []).append((i, head))
    head_outputs: list[str] = []
    columns: list[tuple[int, int]] = []
    for gi, heads in enumerate(groups.values()):
        head_outputs.append(_fused_heads(g, heads, f"g{gi}"))
        columns.extend((i, int(a)) for i, head in heads for a in head.axes)
    n_members = len(model.members)
    position = {c: n for n, c in enumerate(columns)}
    perm = np.array([position[(i, a)] for i in range(n_members) for a in range(3)], dtype=np.int64)
    nodes.append(helper.make_node("Concat", head_outputs, ["heads_cat"], axis=1))
    inits.append(numpy_helper.from_array(perm, "column_order"))
    nodes.append(helper.make_node("Gather", ["heads_cat", "column_order"], ["scaled_targets"], axis=1))
    half = 0.5 * (tmax - tmin)
    const("target_half_range", np.tile(half, n_members))
    const("target_centre", np.tile(tmin + half, n_members))
    nodes.append(helper.make_node("Mul", ["scaled_targets", "target_half_range"], ["t1"]))
    nodes.append(helper.make_node("Add", ["t1", "target_centre"], ["t2"]))
    inits.append(numpy_helper.from_array(np.array([-1, n_members, 3], dtype=np.int64), "members_shape"))
    nodes.append(helper.make_node("Reshape", ["t2", "members_shape"], ["members_m"]))
    nodes.append(helper.make_node("ReduceMean", ["members_m"], ["position_m"], axes=[1], keepdims=0))
    outputs.append(helper.make_tensor_value_info("position_m", TensorProto.DOUBLE, ["N", 3]))
    if n_members > 1:
        outputs.append(helper.make_tensor_value_info("members_m", TensorProto.DOUBLE, ["N", n_members, 3]))
        nodes.append(helper.make_node("ReduceMean", ["members_m"], ["mean_keep"], axes=[1], keepdims=1))
        nodes.append(helper.make_node("Sub", ["members_m", "mean_keep"], ["dev"]))
        nodes.append(helper.make_node("Mul", ["dev", "dev"], ["dev2"]))
        inits.append(numpy_helper.from_array(np.array([1], dtype=np.int64), "member_axis"))
        nodes.append(helper.make_node("ReduceSum", ["dev2", "member_axis"], ["ss"], keepdims=0))
        const("var_div", 1.0 / (n_members - STD_DDOF))
        nodes.append(helper.make_node("Mul", ["ss", "var_div"], ["var"]))
        nodes.append(helper.make_node("Sqrt", ["var"], ["std_m"]))
        outputs.append(helper.make_tensor_value_info("std_m", TensorProto.DOUBLE, ["N", 3]))
    cal = model.calibration
    if cal is not None:
        floor2 = const("sigma_floor2_m2", cal.floor_m * cal.floor_m)
        if n_members > 1:
            scaled = g.op("Mul", ["std_m", const("sigma_scale", cal.scale)])
            var = g.op("Add", [g.op("Mul", [scaled, scaled]), floor2])
        else:  # a single network: the floor alone, one row per input row
            var = g.op("Expand", [floor2, g.op("Shape", ["position_m"])])
        g.op("Sqrt", [var], "sigma_m")
        sig2 = g.op("ReduceSum", [g.op("Mul", ["sigma_m", "sigma_m"]), g.const("sum_axis", [1], np.int64)], keepdims=0)
        g.op("Mul", [g.op("Sqrt", [sig2]), const("radius_factor", cal.radius_factor)], "radius_m")
        outputs.append(helper.make_tensor_value_info("sigma_m", TensorProto.DOUBLE, ["N", 3]))
        outputs.append(helper.make_tensor_value_info("radius_m", TensorProto.DOUBLE, ["N"]))
    outputs.append(helper.make_tensor_value_info("extrapolated", TensorProto.BOOL, ["N"]))
    graph = helper.make_graph(
        nodes,
        "localiser",
        [helper.make_tensor_value_info(input_name, TensorProto.DOUBLE, ["N", n_raw])],
        outputs,
        initializer=inits,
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
    meta = {
        "recipe": str(recipe),
        "input_transform": model.input_transform,
        "data_fingerprint": model.data_fingerprint,
        "scaling": scaling.name,
        "feature_names": json.dumps(names),
        "feature_units": json.dumps([feature_unit(n) for n in names]),
        "feature_frames": json.dumps(
            {"*_px": "image pixels of that eye's camera, origin top left, x right, y down, "
                     f"{IMAGE_WIDTH_PX}x{IMAGE_HEIGHT_PX}",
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
