"""Graph pass: every 3-D convolution as an equivalent 2-D one over (channel x depth).

ONNX Runtime's CPU kernels run the edge network's small, strided 3-D convolutions far below
the speed of its 2-D ones (measured in models/edge.md, section Graph pass: 38 segments through edge-v3 took
9.0 ms with Conv3d and 5.1 ms with this pass, one thread). A 3-D convolution whose input
depth D is known folds depth into channels: input [N, C, D, H, W] is read as
[N, C*D, H, W] (a free reshape), and the output channel (c', d') of a 2-D convolution with
the banded weight

    W2[(c', d'), (c, d), kh, kw] = W[c', c, d - sd*d' + pd, kh, kw]   (0 where outside the kernel)

is the 3-D output [c', d'] (sd the depth stride, pd the depth padding, zero padding in
depth being the band's truncation). Same function up to float summation order; more
multiply-adds (D / kd times), so it pays only where the 3-D kernel is slow: the SegMap
network (wide, stride 1) gets slower with it and does not use it.

    python -m oneshot_models.graph MODEL.onnx...   # rewrites in place, prints sha256
"""
import hashlib
import json
import sys

import numpy as np
import onnx
from onnx import helper, numpy_helper, shape_inference

PASS = "conv3d-as-conv2d"


def _static_shapes(m):
    inferred = shape_inference.infer_shapes(m)
    g = inferred.graph
    shapes = {}
    for v in list(g.value_info) + list(g.input) + list(g.output):
        dims = v.type.tensor_type.shape.dim
        shapes[v.name] = [d.dim_value if d.HasField("dim_value") else None for d in dims]
    return shapes


def conv3d_as_conv2d(m):
    """Rewrites `m` (an onnx.ModelProto) in place; returns the names of the rewritten
    convolutions. Raises ValueError for a 3-D convolution it cannot fold (groups,
    dilation, or an input whose channel and spatial sizes are not static)."""
    shapes = _static_shapes(m)
    g = m.graph
    inits = {i.name: i for i in g.initializer}
    nodes, done = [], []
    for node in g.node:
        if node.op_type != "Conv" or node.input[1] not in inits:
            nodes.append(node)
            continue
        w = numpy_helper.to_array(inits[node.input[1]])
        if w.ndim != 5:
            nodes.append(node)
            continue
        a = {x.name: helper.get_attribute_value(x) for x in node.attribute}
        if a.get("group", 1) != 1 or any(d != 1 for d in a.get("dilations", [1, 1, 1])):
            raise ValueError(f"{node.name}: groups or dilation are not folded")
        if a.get("auto_pad", b"NOTSET") not in (b"NOTSET", "NOTSET"):
            raise ValueError(f"{node.name}: auto_pad is not folded")
        shape = shapes.get(node.input[0])
        if shape is None or len(shape) != 5 or any(s is None for s in shape[1:]):
            raise ValueError(f"{node.name}: input shape {shape} is not static")
        _, c, d, h, wd = shape
        co, _, kd, kh, kw = w.shape
        sd, sh, sw = a.get("strides", [1, 1, 1])
        pads = a.get("pads", [0] * 6)
        pd, ph, pw, pd2, ph2, pw2 = pads
        do = (d + pd + pd2 - kd) // sd + 1
        ho = (h + ph + ph2 - kh) // sh + 1
        wo = (wd + pw + pw2 - kw) // sw + 1
        w2 = np.zeros((co, do, c, d, kh, kw), np.float32)
        for dp in range(do):
            for k in range(kd):
                di = sd * dp + k - pd
                if 0 <= di < d:
                    w2[:, dp, :, di] = w[:, :, k]
        w2 = w2.reshape(co * do, c * d, kh, kw)
        has_bias = len(node.input) > 2 and bool(node.input[2])
        bias = numpy_helper.to_array(inits[node.input[2]]) if has_bias else np.zeros(co, np.float32)
        p = node.name.strip("/").replace("/", "_") + "_2d"
        g.initializer.extend([
            numpy_helper.from_array(w2, p + ".weight"),
            numpy_helper.from_array(np.repeat(bias, do).astype(np.float32), p + ".bias"),
            numpy_helper.from_array(np.array([0, c * d, h, wd], np.int64), p + ".shape_in"),
            numpy_helper.from_array(np.array([0, co, do, ho, wo], np.int64), p + ".shape_out")])
        nodes += [
            helper.make_node("Reshape", [node.input[0], p + ".shape_in"], [p + "_in"],
                             name=node.name + "_fold"),
            helper.make_node("Conv", [p + "_in", p + ".weight", p + ".bias"], [p + "_out"],
                             name=node.name + "_2d", kernel_shape=[kh, kw],
                             pads=[ph, pw, ph2, pw2], strides=[sh, sw],
                             doc_string=json.dumps({
                                 PASS: {"weight": node.input[1],
                                        "bias": node.input[2] if has_bias else "",
                                        "depth": d, "depth_out": do, "kernel_depth": kd,
                                        "stride_depth": sd, "pad_depth": pd}})),
            helper.make_node("Reshape", [p + "_out", p + ".shape_out"], [node.output[0]],
                             name=node.name + "_unfold")]
        done.append(node.name)
    del g.node[:]
    g.node.extend(nodes)
    used = {i for n in g.node for i in n.input}
    keep = [i for i in g.initializer if i.name in used]
    del g.initializer[:]
    g.initializer.extend(keep)
    if done:
        props = {p.key: p for p in m.metadata_props}
        if "oneshot.graph_passes" in props:
            passes = props["oneshot.graph_passes"].value.split(",")
            if PASS not in passes:
                props["oneshot.graph_passes"].value = ",".join(passes + [PASS])
        else:
            p = m.metadata_props.add()
            p.key, p.value = "oneshot.graph_passes", PASS
    onnx.checker.check_model(m)
    return done


def unfolded_initializers(m):
    """The model's initializers by name, with each folded convolution's original 3-D
    weight and bias (as `conv3d_as_conv2d` found them, by their original names) instead
    of the folded ones: what loading a folded model's weights into torch needs."""
    out = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    for node in m.graph.node:
        if node.op_type != "Conv" or not node.doc_string.startswith("{"):
            continue
        info = json.loads(node.doc_string).get(PASS)
        if info is None:
            continue
        w2, b2 = out.pop(node.input[1]), out.pop(node.input[2])
        d, do, kd = info["depth"], info["depth_out"], info["kernel_depth"]
        sd, pd = info["stride_depth"], info["pad_depth"]
        co, kh, kw = w2.shape[0] // do, w2.shape[2], w2.shape[3]
        c = w2.shape[1] // d
        w2 = w2.reshape(co, do, c, d, kh, kw)
        w = np.zeros((co, c, kd, kh, kw), np.float32)
        for k in range(kd):
            # Any output depth whose window holds tap k within the input gives it.
            dp = next((dp for dp in range(do) if 0 <= sd * dp + k - pd < d), None)
            if dp is None:
                raise ValueError(f"{node.name}: tap {k} of the depth kernel is never inside the input")
            w[:, :, k] = w2[:, dp, :, sd * dp + k - pd]
        out[info["weight"]] = w
        if info["bias"]:
            out[info["bias"]] = b2.reshape(co, do)[:, 0].copy()
        stem = node.input[1].removesuffix(".weight")
        out.pop(stem + ".shape_in", None)
        out.pop(stem + ".shape_out", None)
    return out


def rewrite_file(path):
    """Applies the pass to the model file in place; returns (rewritten names, sha256)."""
    m = onnx.load(path)
    done = conv3d_as_conv2d(m)
    onnx.save(m, path)
    with open(path, "rb") as f:
        return done, hashlib.sha256(f.read()).hexdigest()


def main(argv=None):
    for path in (argv if argv is not None else sys.argv[1:]):
        done, sha = rewrite_file(path)
        print(f"{path}: {len(done)} convolutions folded ({', '.join(done) or 'none'}); sha256 {sha}")


if __name__ == "__main__":
    main()
