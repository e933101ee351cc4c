"""Export a localiser to ONNX, built node by node from the numpy weights with ``onnx.helper``.

The graph reads the 21 raw features (``features``, shape (N, 21), float64) and includes the input
scaling: when the model's input transform is affine in the raw features (the plain scaling and the
derived ``gaze`` transforms are) it is one ``MatMul`` + ``Add`` (``Mul`` + ``Add`` for the plain
scaling). A transform that is not affine cannot be written with these few operators; the graph then
starts from the transformed input (``transformed_features``) instead, and ``OnnxExport.input_name``
says so.

Outputs: ``position_m`` (N, 3) (the ensemble mean), ``members_m`` (N, members, 3), for ensembles
``std_m`` (N, 3) (population standard deviation over members, as the numpy runtime), and, for
raw-feature graphs, ``extrapolated`` (N,) bool (any feature outside the scaling limits, or NaN).

Everything stays float64, so onnxruntime agrees with the numpy runtime to rounding (about 1e-15 m).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibrationless.model import LocaliserModel
from calibrationless.runtime import STD_DDOF, _affine_fit, _resolve_transform

OPSET = 17


@dataclass
class OnnxExport:
    path: Path
    input_name: str  # "features" (raw) or "transformed_features"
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


def build_onnx(model: LocaliserModel):
    """The ``onnx.ModelProto`` for ``model`` and the name of its input."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    scaling = model.scaling
    fmin, fmax, tmin, tmax = scaling._arrays()
    affine = _affine_fit(_resolve_transform(model.input_transform), scaling)
    n_raw = len(scaling.feature_names)
    inits: list = []
    nodes: list = []

    def const(name: str, value) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=np.float64), name))
        return name

    if any(a == "softplus" for m in model.members for h in m for a in h.activations):
        const("one", np.array(1.0))
    outputs = []
    if affine is not None:
        input_name = "features"
        a_mat, c_vec = affine
        if a_mat.shape[0] == a_mat.shape[1] and np.array_equal(a_mat, np.diag(np.diag(a_mat))):
            nodes.append(helper.make_node("Mul", [input_name, const("scale_gain", np.diag(a_mat))], ["scaled_mul"]))
        else:
            nodes.append(helper.make_node("MatMul", [input_name, const("scale_matrix", a_mat)], ["scaled_mul"]))
        nodes.append(helper.make_node("Add", ["scaled_mul", const("scale_offset", c_vec)], ["net_input"]))
        n_in = n_raw
        # extrapolation flag: outside the limits, or NaN (fails both comparisons)
        nodes.append(helper.make_node("GreaterOrEqual", [input_name, const("feature_min", fmin)], ["ge_min"]))
        nodes.append(helper.make_node("LessOrEqual", [input_name, const("feature_max", fmax)], ["le_max"]))
        nodes.append(helper.make_node("And", ["ge_min", "le_max"], ["inside"]))
        nodes.append(helper.make_node("Not", ["inside"], ["outside"]))
        nodes.append(helper.make_node("Cast", ["outside"], ["outside_i"], to=TensorProto.INT32))
        nodes.append(helper.make_node("ReduceMax", ["outside_i"], ["any_outside"], axes=[1], keepdims=0))
        nodes.append(helper.make_node("Cast", ["any_outside"], ["extrapolated"], to=TensorProto.BOOL))
    else:
        input_name = "transformed_features"
        n_in = model.members[0][0].weights[0].shape[0]
        nodes.append(helper.make_node("Identity", [input_name], ["net_input"]))

    # every head as its own chain; outputs concatenated, then reordered to (member, axis)
    head_outputs: list[str] = []
    columns: list[tuple[int, int]] = []
    for i, member in enumerate(model.members):
        for j, head in enumerate(member):
            h = "net_input"
            for k, (w, b, act) in enumerate(zip(head.weights, head.biases, head.activations, strict=True)):
                p = f"m{i}_h{j}_l{k}"
                nodes.append(helper.make_node("MatMul", [h, const(f"{p}_W", w)], [f"{p}_mm"]))
                nodes.append(helper.make_node("Add", [f"{p}_mm", const(f"{p}_b", b)], [f"{p}_z"]))
                h = _act_nodes(helper, act, f"{p}_z", p, nodes)
            head_outputs.append(h)
            columns.extend((i, int(a)) for a in head.axes)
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
    outputs.append(helper.make_tensor_value_info("members_m", TensorProto.DOUBLE, ["N", n_members, 3]))
    if n_members > 1:
        nodes.append(helper.make_node("ReduceMean", ["members_m"], ["mean_keep"], axes=[1], keepdims=1))
        nodes.append(helper.make_node("Sub", ["members_m", "mean_keep"], ["dev"]))
        nodes.append(helper.make_node("Mul", ["dev", "dev"], ["dev2"]))
        inits.append(numpy_helper.from_array(np.array([1], dtype=np.int64), "member_axis"))
        nodes.append(helper.make_node("ReduceSum", ["dev2", "member_axis"], ["ss"], keepdims=0))
        const("var_div", 1.0 / (n_members - STD_DDOF))
        nodes.append(helper.make_node("Mul", ["ss", "var_div"], ["var"]))
        nodes.append(helper.make_node("Sqrt", ["var"], ["std_m"]))
        outputs.append(helper.make_tensor_value_info("std_m", TensorProto.DOUBLE, ["N", 3]))
    if affine is not None:
        outputs.append(helper.make_tensor_value_info("extrapolated", TensorProto.BOOL, ["N"]))
    graph = helper.make_graph(
        nodes,
        "localiser",
        [helper.make_tensor_value_info(input_name, TensorProto.DOUBLE, ["N", n_in])],
        outputs,
        initializer=inits,
    )
    onnx_model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="calibrationless"
    )
    onnx_model.ir_version = 8  # readable by onnxruntime releases from 1.10 on
    recipe = model.recipe.get("name", "") if isinstance(model.recipe, dict) else ""
    for key, value in (("recipe", str(recipe)), ("input_transform", model.input_transform),
                       ("data_fingerprint", model.data_fingerprint), ("scaling", scaling.name)):
        entry = onnx_model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(onnx_model)
    return onnx_model, input_name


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
