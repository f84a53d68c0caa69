"""The conv3d-as-conv2d graph pass (oneshot_models/graph.py) against torch's Conv3d.

    cd models && ../.venv-train/bin/python -m unittest tests.test_graph
"""
import os
import tempfile
import unittest

import numpy as np
import onnx
import onnxruntime as ort
import torch
from torch import nn

from oneshot_models.graph import conv3d_as_conv2d, rewrite_file, unfolded_initializers


class Net(nn.Module):
    """Strides, paddings and kernels that differ per axis, a conv without bias, and one
    that is already 2-D after a reshape-free path (left alone)."""

    def __init__(self):
        super().__init__()
        self.a = nn.Conv3d(2, 5, (3, 3, 3), stride=2, padding=1)
        self.b = nn.Conv3d(5, 4, (3, 1, 3), stride=(1, 2, 1), padding=(0, 0, 1), bias=False)
        self.c = nn.Conv3d(4, 3, (2, 3, 3), stride=(2, 1, 1), padding=(1, 1, 1))

    def forward(self, x):
        return self.c(torch.relu(self.b(torch.relu(self.a(x)))))


def run(path, x):
    o = ort.SessionOptions()
    o.intra_op_num_threads = 1
    return ort.InferenceSession(path, o, providers=["CPUExecutionProvider"]).run(None, {"x": x})[0]


class Graph(unittest.TestCase):
    def test_folded_convolutions_match_torch(self):
        torch.manual_seed(1)
        net = Net().eval()
        x = torch.rand(3, 2, 9, 10, 11)
        with torch.no_grad():
            want = net(x).numpy()
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "n.onnx")
            torch.onnx.export(net, (x,), p, input_names=["x"], output_names=["y"],
                              dynamic_axes={"x": {0: "b"}, "y": {0: "b"}}, opset_version=17,
                              dynamo=False)
            before = run(p, x.numpy())
            done, sha = rewrite_file(p)
            self.assertEqual(len(done), 3)
            self.assertEqual(len(sha), 64)
            m = onnx.load(p)
            self.assertTrue(all(len(i.dims) != 5 for i in m.graph.initializer))
            meta = {q.key: q.value for q in m.metadata_props}
            self.assertEqual(meta["oneshot.graph_passes"], "conv3d-as-conv2d")
            got = run(p, x.numpy())
            self.assertEqual(got.shape, want.shape)
            np.testing.assert_allclose(before, want, atol=1e-5)
            np.testing.assert_allclose(got, want, atol=1e-5)
            # Another batch size (dynamic batch kept), and a second pass changes nothing.
            x1 = torch.rand(1, 2, 9, 10, 11)
            with torch.no_grad():
                np.testing.assert_allclose(run(p, x1.numpy()), net(x1).numpy(), atol=1e-5)
            # The original 3-D weights come back exactly (what loading into torch needs).
            back = unfolded_initializers(onnx.load(p))
            for name, t in net.state_dict().items():
                np.testing.assert_array_equal(back[name], t.numpy(), err_msg=name)
            self.assertEqual(set(back), set(net.state_dict()))
            self.assertEqual(rewrite_file(p)[0], [])
            self.assertEqual({q.key: q.value for q in onnx.load(p).metadata_props}
                             ["oneshot.graph_passes"], "conv3d-as-conv2d")

    def test_grouped_convolution_is_refused(self):
        net = nn.Conv3d(4, 4, 3, padding=1, groups=2).eval()
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "g.onnx")
            torch.onnx.export(net, (torch.rand(1, 4, 4, 4, 4),), p, input_names=["x"],
                              opset_version=17, dynamo=False)
            with self.assertRaisesRegex(ValueError, "groups"):
                conv3d_as_conv2d(onnx.load(p))


if __name__ == "__main__":
    unittest.main()
