"""Tiny known-answer ONNX models for the Rust tests of the `scales` input (width 3 or 5,
`oneshot.scales` metadata): `descriptor[k]` = `scales[k]` for k < width, `descriptor[width]`
= the number of occupied voxels, the rest 0. Written to models/tests/scales_probe/ by

    cd models && ../.venv-train/bin/python -m oneshot_models.probe tests/scales_probe
"""
import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from .nets import SCALE_NAMES

CELLS = 16 * 32 * 32
DIM = 64

# name: (width, oneshot.scales or None)
PROBES = {
    "width5.onnx": (5, SCALE_NAMES[5]),
    "width5_no_meta.onnx": (5, None),
    "width3_wrong_meta.onnx": (3, SCALE_NAMES[5]),
    "width4.onnx": (4, None),
}


def probe(width, scales_meta):
    """The probe model of that `scales` width and metadata."""
    e = np.zeros((width + 1, DIM), np.float32)
    e[np.arange(width + 1), np.arange(width + 1)] = 1.0
    nodes = [
        helper.make_node("Reshape", ["voxels", "flat_shape"], ["flat"]),
        helper.make_node("ReduceSum", ["flat", "axis1"], ["count"], keepdims=1),
        helper.make_node("Concat", ["scales", "count"], ["x"], axis=1),
        helper.make_node("MatMul", ["x", "embed"], ["descriptor"]),
    ]
    inits = [numpy_helper.from_array(np.array([-1, CELLS], np.int64), "flat_shape"),
             numpy_helper.from_array(np.array([1], np.int64), "axis1"),
             numpy_helper.from_array(e, "embed")]
    graph = helper.make_graph(
        nodes, "scales_probe",
        [helper.make_tensor_value_info("voxels", TensorProto.FLOAT, ["batch", 1, 16, 32, 32]),
         helper.make_tensor_value_info("scales", TensorProto.FLOAT, ["batch", width])],
        [helper.make_tensor_value_info("descriptor", TensorProto.FLOAT, ["batch", DIM])], inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)],
                          producer_name="oneshot_models.probe")
    m.ir_version = 8
    meta = {"oneshot.model_id": f"scales-probe-{width}", "oneshot.descriptor_dim": str(DIM),
            "oneshot.grid": "32x32x16", "oneshot.voxel_m": "0.1"}
    if scales_meta is not None:
        meta["oneshot.scales"] = scales_meta
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(m)
    return m


def main(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    for name, (w, meta) in PROBES.items():
        onnx.save(probe(w, meta), os.path.join(out_dir, name))


if __name__ == "__main__":
    main(sys.argv[1])
