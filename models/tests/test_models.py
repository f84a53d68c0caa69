"""One training step on a tiny batch, export, parity, and the segment-file reader.

    cd models && ../.venv-train/bin/python -m unittest discover -s tests
"""
import json
import os
import struct
import tempfile
import unittest

import numpy as np
import torch

from oneshot_models import export as ex
from oneshot_models.data import Segments, concat
from oneshot_models.nets import ARCHS
from oneshot_models import train as tr
from oneshot_models.train import ClassHead, augment, batch_all_loss, batch_hard_loss, train_step


def write_segments(path, n, z_range=True, classes=None, sources=None):
    """A file in the OSSEGS01 layout written by daemon/src/describe/dataset.rs (with
    `z_range` = -k, 10 + k for segment k), or without `z_range` as written before it; every
    segment of class 10 and source 0 unless `classes` / `sources` (length n) say otherwise."""
    fields = ["scales", "object", "source", "frame", "points", "purity", "class", "voxels"]
    header = {"grid": {"nx": 32, "ny": 32, "nz": 16, "voxel_m": 0.1}, "count": n,
              "sources": [{"dataset": "x", "world": "w"}],
              "fields": fields + (["z_range"] if z_range else [])}
    h = json.dumps(header).encode()
    rng = np.random.default_rng(0)
    vox = (rng.random((n, 16 * 32 * 32)) < 0.05)
    with open(path, "wb") as f:
        f.write(b"OSSEGS01" + struct.pack("<I", len(h)) + h)
        f.write(np.arange(3 * n, dtype="<f4").tobytes())
        cls = np.full(n, 10) if classes is None else np.asarray(classes)
        src = np.zeros(n) if sources is None else np.asarray(sources)
        for col in [np.arange(n) // 2, src, np.arange(n), np.full(n, 50), None, cls]:
            f.write((np.full(n, 0.9, "<f4") if col is None else col.astype("<u4")).tobytes())
        f.write(np.packbits(vox, axis=1, bitorder="little").tobytes())
        if z_range:
            k = np.arange(n, dtype="<f4")
            f.write(np.stack([-k, 10 + k], 1).astype("<f4").tobytes())
    return vox


class Models(unittest.TestCase):
    def test_reader(self):
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "s.seg")
            vox = write_segments(p, 6)
            s = Segments(p)
            self.assertEqual(s.count, 6)
            self.assertEqual(list(s.object), [0, 0, 1, 1, 2, 2])
            np.testing.assert_array_equal(s.voxels([3])[0, 0].reshape(-1), vox[3].astype(np.float32))
            self.assertEqual(s.scales[1].tolist(), [3.0, 4.0, 5.0])
            self.assertEqual(s.scale_inputs([1, 2], 5).tolist(),
                             [[3.0, 4.0, 5.0, -1.0, 11.0], [6.0, 7.0, 8.0, -2.0, 12.0]])
            self.assertEqual(s.scale_inputs([1], 3).tolist(), [[3.0, 4.0, 5.0]])

    def test_reader_of_files_without_z_range(self):
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "old.seg")
            vox = write_segments(p, 4, z_range=False)
            s = Segments(p)
            self.assertIsNone(s.z_range)
            np.testing.assert_array_equal(s.voxels([2])[0, 0].reshape(-1), vox[2].astype(np.float32))
            self.assertEqual(s.scale_inputs([0], 3).tolist(), [[0.0, 1.0, 2.0]])
            with self.assertRaisesRegex(ValueError, "no z_range"):
                s.scale_inputs([0], 5)
            # Mixed with a new file, the concatenation has no z_range either.
            q = os.path.join(d, "new.seg")
            write_segments(q, 2)
            self.assertIsNone(concat([p, q]).z_range)
            self.assertEqual(concat([q, q]).z_range[:, 0].tolist(), [0.0, -1.0, 0.0, -1.0])
            # A file whose size does not match its fields.
            with open(p, "ab") as f:
                f.write(b"\0" * 8)
            with self.assertRaisesRegex(ValueError, "does not match"):
                Segments(p)

    def test_concat_keeps_files_apart(self):
        with tempfile.TemporaryDirectory() as d:
            a, b = os.path.join(d, "a.seg"), os.path.join(d, "b.seg")
            va, vb = write_segments(a, 4), write_segments(b, 6)
            s = concat([a, b])
            self.assertEqual(s.count, 10)
            # Objects 0, 1 of a; b's 0, 1, 2 become 2, 3, 4.
            self.assertEqual(list(s.object), [0, 0, 1, 1, 2, 2, 3, 3, 4, 4])
            self.assertEqual(list(s.source), [0] * 4 + [1] * 6)
            np.testing.assert_array_equal(s.voxels([5])[0, 0].reshape(-1), vb[1].astype(np.float32))
            np.testing.assert_array_equal(s.voxels([2])[0, 0].reshape(-1), va[2].astype(np.float32))
            self.assertEqual(s.scales[4].tolist(), [0.0, 1.0, 2.0])

    def test_losses_known_answers(self):
        e = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0], [0.0, 5.0]])
        lab = torch.tensor([0, 0, 1, 1])
        # Anchor 0: farthest positive 1, nearest negative 3 -> hinge(1 - 3 + 1) = 0, etc.
        loss, acc = batch_hard_loss(e, lab, 1.0)
        d = torch.cdist(e, e)
        want = np.mean([max(0, 1 - d[0, 2].item() + 1), max(0, 1 - d[1, 2].item() + 1),
                        max(0, 2 - d[2, 0].item() + 1), max(0, 2 - d[3, 1].item() + 1)])
        self.assertAlmostEqual(loss.item(), want, places=5)
        self.assertEqual(acc.item(), 1.0)
        la, _ = batch_all_loss(e, lab, 0.0)
        self.assertGreater(la.item(), 0.0)

    def test_augment_keeps_shape_and_removes_at_most(self):
        v = torch.zeros(4, 1, 16, 32, 32)
        v[:, :, 4:12, 11:21, 6:26] = 1
        out = augment(v, np.random.default_rng(0))
        self.assertEqual(out.shape, v.shape)
        self.assertTrue(((out == 0) | (out == 1)).all())
        self.assertTrue(0 < out.sum() <= v.sum() * 1.05)

    def test_step_export_parity(self):
        torch.manual_seed(0)
        for arch in ARCHS:
            m = ARCHS[arch]()
            opt = torch.optim.Adam(m.parameters(), lr=1e-3)
            v = (torch.rand(8, 1, 16, 32, 32) < 0.05).float()
            s = torch.rand(8, m.scale_dims)
            lab = torch.arange(4).repeat_interleave(2)
            before = [p.clone() for p in m.parameters()]
            loss, _ = batch_hard_loss(m(v, s), lab, 0.0)
            opt.zero_grad()
            loss.backward()
            opt.step()
            self.assertTrue(any((a != b).any() for a, b in zip(before, m.parameters())))
            with tempfile.TemporaryDirectory() as d:
                p = os.path.join(d, f"{arch}.onnx")
                sha = ex.export(m, p)
                self.assertEqual(len(sha), 64)
                import onnx
                meta = {q.key: q.value for q in onnx.load(p).metadata_props}
                self.assertEqual(meta["oneshot.model_id"], m.model_id)
                self.assertEqual(meta["oneshot.descriptor_dim"], "64")
                self.assertEqual(meta["oneshot.grid"], "32x32x16")
                # Width 5 says what it holds; width 3 says nothing, as the shipped files.
                if m.scale_dims == 5:
                    self.assertEqual(meta["oneshot.scales"], "extent_x,extent_y,extent_z,z_min_m,z_max_m")
                else:
                    self.assertNotIn("oneshot.scales", meta)
                # edge's 3-D convolutions are folded into 2-D ones, segmap's are not.
                ranks = [len(i.dims) for i in onnx.load(p).graph.initializer
                         if i.name.endswith("weight") and len(i.dims) >= 4]
                if m.fold_conv3d:
                    self.assertEqual(meta["oneshot.graph_passes"], "conv3d-as-conv2d")
                    self.assertEqual(ranks, [4, 4, 4])
                else:
                    self.assertNotIn("oneshot.graph_passes", meta)
                    self.assertEqual(ranks, [5, 5, 5])
                # Batch 3 (dynamic batch) through ONNX Runtime matches torch.
                self.assertLess(ex.parity(m, p, v[:3].numpy(), s[:3].numpy()), 1e-4)

    def test_class_head_labels_and_step(self):
        head = ClassHead([10, 50, 70])
        self.assertEqual(head.labels([50, 10, 99, 70]).tolist(), [1, 0, -1, 2])
        torch.manual_seed(0)
        m0 = ARCHS["edge-height"]()
        m1 = ARCHS["edge-height"]()
        m1.load_state_dict(m0.state_dict())
        v = (torch.rand(8, 1, 16, 32, 32) < 0.05).float()
        s = torch.rand(8, 5)
        lab = torch.arange(4).repeat_interleave(2)
        cls = head.labels([10, 10, 50, 50, 70, 70, 99, 99])
        m0.train()
        m1.train()
        # The same network and batch: the loss with the head is the triplet loss + W x CE
        # (the unknown class 99 ignored), and the head's weights and the network's change.
        with torch.no_grad():
            ce = torch.nn.functional.cross_entropy(head.fc(m1(v, s))[:6], cls[:6]).item()
        h_before = head.fc.weight.clone()
        o0 = torch.optim.Adam(m0.parameters(), lr=1e-3)
        o1 = torch.optim.Adam(list(m1.parameters()) + list(head.parameters()), lr=1e-3)
        l0, _, c0 = train_step(m0, o0, v, s, lab, batch_hard_loss, 0.0)
        l1, _, c1 = train_step(m1, o1, v, s, lab, batch_hard_loss, 0.0, head, cls, 0.3)
        self.assertTrue(np.isnan(c0))
        self.assertTrue(0.0 <= c1 <= 1.0)
        self.assertAlmostEqual(l1.item() - l0.item(), 0.3 * ce, places=4)
        self.assertTrue((head.fc.weight != h_before).any())
        self.assertTrue(any((a != b).any() for a, b in zip(m0.parameters(), m1.parameters())))
        # On the layer before the descriptor (256-d for edge): the loss adds W x CE of that
        # layer's classification; detached, the head sees no more forward passes.
        hh = ClassHead.for_model([10, 50, 70], m1, "hidden")
        self.assertEqual(hh.fc.in_features, 256)
        with torch.no_grad():
            e = m1(v, s)
            ce_h = torch.nn.functional.cross_entropy(hh.fc(hh.features(e))[:6], cls[:6]).item()
            l_tr = batch_hard_loss(e, lab, 0.0)[0].item()
        oh = torch.optim.Adam(list(m1.parameters()) + list(hh.parameters()), lr=1e-3)
        lh, _, _ = train_step(m1, oh, v, s, lab, batch_hard_loss, 0.0, hh, cls, 0.5)
        self.assertAlmostEqual(lh.item(), l_tr + 0.5 * ce_h, places=4)
        hh.detach()
        m1(v, s)
        self.assertEqual(hh._seen, {})
        with self.assertRaises(ValueError):
            ClassHead([10], on="fc1")
        # No counted segment: zero cross-entropy, nan accuracy.
        z, acc = head.loss(m1(v, s), torch.full((8,), -1))
        self.assertEqual(z.item(), 0.0)
        self.assertTrue(np.isnan(acc))

    def test_train_with_class_head_exports_the_descriptor_only(self):
        """`train.main` with --class-weight on tiny files: the head trains (logged) and the
        export has the same inputs, outputs and shapes as the network without it."""
        import onnx

        def io(m):
            dims = lambda t: [x.dim_param or x.dim_value for x in t.type.tensor_type.shape.dim]
            return ([(i.name, dims(i)) for i in m.graph.input],
                    [(o.name, dims(o)) for o in m.graph.output],
                    sorted(i.name for i in m.graph.initializer))
        with tempfile.TemporaryDirectory() as d:
            a, va = os.path.join(d, "a.seg"), os.path.join(d, "v.seg")
            n = 16
            write_segments(a, n, classes=[(10, 50, 70)[k // 2 % 3] for k in range(n)])
            write_segments(va, n, sources=np.arange(n) % 2)
            outs = {}
            for w, on in [(0.0, "descriptor"), (0.3, "descriptor"), (0.3, "hidden")]:
                out = os.path.join(d, f"m{w}{on}.onnx")
                tr.main(["--arch", "edge-height", "--train", a, "--val", va, "--out", out,
                         "--epochs", "2", "--steps-per-epoch", "2", "--warmup-epochs", "1",
                         "--p", "4", "--k", "2", "--class-weight", str(w), "--class-head-on", on])
                with open(out + ".train.json") as f:
                    outs[w if on == "descriptor" else on] = (onnx.load(out), json.load(f))
            log = outs[0.3][1]
            self.assertEqual(log["class_head"], {"classes": [10, 50, 70], "weight": 0.3,
                                                 "on": "descriptor", "exported": False})
            self.assertEqual(outs["hidden"][1]["class_head"]["on"], "hidden")
            self.assertEqual(io(outs["hidden"][0]), io(outs[0.0][0]))
            self.assertTrue(all(0.0 <= e["class_acc"] <= 1.0 for e in log["epochs"]))
            self.assertNotIn("class_head", outs[0.0][1])
            self.assertNotIn("class_acc", outs[0.0][1]["epochs"][0])

            self.assertEqual(io(outs[0.3][0]), io(outs[0.0][0]))
            self.assertEqual(io(outs[0.3][0])[1], [("descriptor", ["batch", 64])])
            self.assertEqual(io(outs[0.3][0])[0], [("voxels", ["batch", 1, 16, 32, 32]), ("scales", ["batch", 5])])

    def test_scales_probes_are_what_probe_py_writes(self):
        """The committed probe models of the Rust tests: known answers through ONNX Runtime."""
        import onnxruntime as ort
        from oneshot_models import probe
        here = os.path.join(os.path.dirname(__file__), "scales_probe")
        for name, (w, meta) in probe.PROBES.items():
            with open(os.path.join(here, name), "rb") as f:
                self.assertEqual(f.read(), probe.probe(w, meta).SerializeToString(), name)
        sess = ort.InferenceSession(os.path.join(here, "width5.onnx"), providers=["CPUExecutionProvider"])
        v = np.zeros((1, 1, 16, 32, 32), np.float32)
        v[0, 0, 3, 4, :6] = 1.0
        d = sess.run(None, {"voxels": v, "scales": np.array([[1, 2, 3, -1.5, 2.5]], np.float32)})[0]
        self.assertEqual(d[0, :7].tolist(), [1.0, 2.0, 3.0, -1.5, 2.5, 6.0, 0.0])


if __name__ == "__main__":
    unittest.main()
