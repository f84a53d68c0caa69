"""ONNX export (opset 17, dynamic batch, dynamo=False) with oneshot metadata, and the
ONNX Runtime vs torch parity check."""
import hashlib
import numpy as np
import onnx
import torch

from .graph import conv3d_as_conv2d

INPUTS = ["voxels", "scales"]
OUTPUTS = ["descriptor"]


def export(model, path, shape=(16, 32, 32)):
    """Exports `model`; its 3-D convolutions are folded into 2-D ones (graph.py) when the
    class says `fold_conv3d`."""
    model.eval()
    v = torch.zeros((2, 1) + tuple(shape))
    width = getattr(model, "scale_dims", 3)
    s = torch.ones((2, width))
    torch.onnx.export(model, (v, s), path, input_names=INPUTS, output_names=OUTPUTS,
                      dynamic_axes={"voxels": {0: "batch"}, "scales": {0: "batch"},
                                    "descriptor": {0: "batch"}},
                      opset_version=17, dynamo=False)
    m = onnx.load(path)
    meta = {"oneshot.model_id": model.model_id,
            "oneshot.descriptor_dim": str(model.fc2.out_features),
            "oneshot.grid": "x".join(str(d) for d in shape[::-1]),
            "oneshot.voxel_m": "0.1"}
    if width != 3:
        from .nets import SCALE_NAMES
        meta["oneshot.scales"] = SCALE_NAMES[width]
    for k, val in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, val
    if getattr(model, "fold_conv3d", False):
        conv3d_as_conv2d(m)
    onnx.checker.check_model(m)
    onnx.save(m, path)
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def parity(model, path, voxels, scales, threads=1):
    """Largest absolute difference between torch and ONNX Runtime on these inputs."""
    import onnxruntime as ort
    model.eval()
    with torch.no_grad():
        ref = model(torch.from_numpy(voxels), torch.from_numpy(scales)).numpy()
    o = ort.SessionOptions()
    o.intra_op_num_threads = threads
    sess = ort.InferenceSession(path, o, providers=["CPUExecutionProvider"])
    got = sess.run(OUTPUTS, {"voxels": voxels, "scales": scales})[0]
    return float(np.abs(ref - got).max())


def box_fixture(width=3):
    """The Rust voxelizer's known-answer box (daemon/src/describe/voxel.rs tests): a solid
    2.0 x 1.0 x 0.8 m box fills x 6..=25, y 11..=20, z 4..=11; extent 1.95, 0.95, 0.75 m;
    centred on the sensor, its points span z -0.375..0.375 m (width 5's z_min, z_max)."""
    v = np.zeros((1, 1, 16, 32, 32), np.float32)
    v[0, 0, 4:12, 11:21, 6:26] = 1.0
    s = [1.95, 0.95, 0.75] + ([-0.375, 0.375] if width == 5 else [])
    return v, np.array([s], np.float32)


def write_fixture(model, path):
    """Descriptor of the box fixture by torch, for the Rust end-to-end test."""
    import json
    v, s = box_fixture(getattr(model, "scale_dims", 3))
    model.eval()
    with torch.no_grad():
        d = model(torch.from_numpy(v), torch.from_numpy(s)).numpy()[0]
    with open(path, "w") as f:
        json.dump({"input": "box 2.0x1.0x0.8 m (voxel x 6..=25, y 11..=20, z 4..=11), "
                            f"scales {[round(float(x), 3) for x in s[0]]}",
                   "descriptor": [float(x) for x in d]}, f)
