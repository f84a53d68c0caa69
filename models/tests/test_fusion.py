"""The fused descriptor: the patch sidecar reader, the PR-AUC against known answers, one
training step of each head on a tiny batch, export, ONNX Runtime parity.

    cd models && ../.venv-train/bin/python -m unittest discover -s tests
"""
import json
import os
import struct
import tempfile
import unittest

import numpy as np
import torch

from oneshot_models import fusion as fu
from oneshot_models.data import Patches, Segments
from oneshot_models.nets import SCALE_NAMES
from oneshot_models.train import batch_hard_loss
from oneshot_models.vision import Backbone

from test_models import write_segments

MODELS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def write_patches(path, in_view, size, rng):
    """A file in the OSPATCH1 layout written by daemon/src/describe/patch.rs."""
    n, m = len(in_view), int(np.sum(in_view))
    h = json.dumps({"size": size, "count": n, "in_view": m}).encode()
    boxes = np.zeros((n, 4), "<f4")
    boxes[in_view] = [10.0, 20.0, 32.0, 1.0]
    rgb = rng.integers(0, 256, (m, size, size, 3), dtype=np.uint8)
    with open(path, "wb") as f:
        f.write(b"OSPATCH1" + struct.pack("<I", len(h)) + h)
        f.write(np.asarray(in_view, np.uint8).tobytes() + boxes.tobytes() + rgb.tobytes())
    return rgb


class Fusion(unittest.TestCase):
    def test_patch_reader(self):
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "s.patch")
            iv = np.array([1, 0, 1, 1, 0, 1], bool)
            rgb = write_patches(p, iv, 8, np.random.default_rng(0))
            pt = Patches(p)
            self.assertEqual((pt.count, pt.size), (6, 8))
            self.assertEqual(pt.index.tolist(), [0, -1, 1, 2, -1, 3])
            np.testing.assert_array_equal(pt.chw([3])[0], rgb[2].transpose(2, 0, 1))
            self.assertEqual(pt.boxes[2].tolist(), [10.0, 20.0, 32.0, 1.0])

    def test_pr_auc_known_answers(self):
        # Perfect separation: every positive nearer than every negative -> AUC 1.
        dist = np.array([[0.0, 4.0], [4.0, 0.0]])
        same = np.eye(2, dtype=bool)
        self.assertAlmostEqual(fu.pr_auc(dist, same), 1.0, places=6)
        # The negative nearer than the positive: precision 0 at recall 0 (first bin), then
        # precision 0.5 at recall 1 (last bin): the trapezoid (0, 0)-(1, 0.5) -> 0.25.
        self.assertAlmostEqual(fu.pr_auc(np.array([[4.0, 0.0]]), np.array([[True, False]])), 0.25, places=6)

    def test_trunk_is_the_net_its_file_names(self):
        """edge.onnx (edge-v4) gives an EdgeHeightNet trunk (5 scales), edge-v3.onnx an
        EdgeNet one (3): with the file's own dense layers on top, the trunk's features give
        exactly the file's descriptors (ONNX Runtime); a file whose id and scales disagree
        is refused."""
        import onnx
        import onnxruntime as ort
        from oneshot_models.graph import unfolded_initializers
        from oneshot_models.nets import EdgeHeightNet, EdgeNet
        rng = np.random.default_rng(1)
        v = (rng.random((4, 1, 16, 32, 32)) < 0.05).astype(np.float32)
        for name, cls, width in [("edge.onnx", EdgeHeightNet, 5), ("edge-v3.onnx", EdgeNet, 3)]:
            path = os.path.join(MODELS, name)
            trunk = fu.LidarTrunk(path)
            self.assertIs(fu.trunk_net(onnx.load(path), path), cls)
            self.assertEqual(trunk.scale_dims, width)
            self.assertEqual(trunk.model_id, cls.model_id)
            s = rng.normal(size=(4, width)).astype(np.float32)
            e = cls()
            e.load_state_dict({k: torch.from_numpy(a.copy())
                               for k, a in unfolded_initializers(onnx.load(path)).items()})
            e.eval()
            with torch.no_grad():
                lf = trunk(torch.from_numpy(v), torch.from_numpy(s))
                self.assertEqual(tuple(lf.shape), (4, fu.lidar_features(width)))
                got = e.fc2(torch.relu(e.bn(e.fc1(lf)))).numpy()
            sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
            want = sess.run(["descriptor"], {"voxels": v, "scales": s})[0]
            self.assertLess(float(np.abs(got - want).max()), 1e-4, name)
        m = onnx.load(os.path.join(MODELS, "edge-v3.onnx"))
        for p in m.metadata_props:
            if p.key == "oneshot.model_id":
                p.value = "edge-v4"
        with self.assertRaisesRegex(ValueError, "width 3"):
            fu.trunk_net(m, "edge-v3 relabelled")

    def test_train_step_export_parity(self):
        for trunk_file in ["edge.onnx", "edge-v3.onnx"]:
            with self.subTest(trunk=trunk_file):
                self.train_step_export_parity(os.path.join(MODELS, trunk_file))

    def train_step_export_parity(self, trunk_file):
        torch.manual_seed(0)
        rng = np.random.default_rng(0)
        with tempfile.TemporaryDirectory() as d:
            sp, pp = os.path.join(d, "s.seg"), os.path.join(d, "s.patch")
            write_segments(sp, 8)
            write_patches(pp, np.ones(8, bool), 64, rng)
            seg, pat = Segments(sp), Patches(pp)
            trunk, bb = fu.LidarTrunk(trunk_file), Backbone((64, 64))
            w = trunk.scale_dims
            f = fu.Features(seg, pat, trunk, bb)
            self.assertEqual(tuple(f.lidar.shape), (8, fu.lidar_features(w)))
            # The scales part of the features is the segments' own (width 5: with z_range).
            np.testing.assert_array_equal(f.lidar[:, -w:].numpy(), seg.scale_inputs(np.arange(8), w))
            self.assertEqual(tuple(f.image.shape), (8, 112, 4, 4))
            lab = torch.from_numpy(f.object.astype(np.int64))
            heads = {}
            for kind in ["lidar", "vision", "fused"]:
                head = fu.Head(kind != "vision", kind != "lidar", 112, scale_dims=w)
                if kind == "fused":
                    fu.init_from(head, heads["lidar"], heads["vision"])
                    # Started from the baselines, the fused head equals the LiDAR head.
                    head.eval()
                    with torch.no_grad():
                        np.testing.assert_allclose(head(f.lidar, f.image).numpy(),
                                                   heads["lidar"](f.lidar, f.image).numpy(), atol=1e-5)
                head.train()
                opt = torch.optim.Adam(head.parameters(), lr=1e-3)
                before = [p.clone() for p in head.parameters()]
                loss, _ = batch_hard_loss(head(f.lidar, f.image), lab, 0.0)
                opt.zero_grad()
                loss.backward()
                opt.step()
                self.assertTrue(np.isfinite(loss.item()))
                self.assertTrue(any((a != b).any() for a, b in zip(before, head.parameters())))
                head.eval()
                heads[kind] = head
                full = fu.Full(kind, head, trunk, bb)
                path = os.path.join(d, f"{kind}.onnx")
                fu.export(full, path, 64)
                import onnx
                meta = {p.key: p.value for p in onnx.load(path).metadata_props}
                self.assertEqual(meta["oneshot.inputs"], ",".join(full.inputs()))
                self.assertEqual(meta["oneshot.patch_size"], "64")
                uses_scales = "scales" in full.inputs()
                self.assertEqual(meta.get("oneshot.scales"),
                                 SCALE_NAMES[5] if uses_scales and w == 5 else None)
                self.assertEqual(meta.get("oneshot.lidar_trunk"),
                                 trunk.model_id if kind != "vision" else None)
                feeds = {"voxels": seg.voxels(np.arange(5)), "scales": seg.scale_inputs(np.arange(5), w),
                         "patches": pat.chw(np.arange(5))}
                self.assertLess(fu.parity(full, path, feeds), 1e-4)
                # The frozen backbones did not change.
                self.assertFalse(any(p.requires_grad for p in trunk.parameters()))
                self.assertFalse(any(p.requires_grad for p in bb.parameters()))


if __name__ == "__main__":
    unittest.main()
