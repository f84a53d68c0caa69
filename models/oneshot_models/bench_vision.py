"""Times the image-branch options on one ONNX Runtime thread: one Lite0 pass per patch
(140x140 full backbone, 64x64 / 48x48 truncated) vs one pass per image (full, half,
quarter resolution) whose feature map ROI pooling would crop per segment box.

    cd models && ../.venv-train/bin/python -m oneshot_models.bench_vision
"""
import sys, time, os, tempfile, numpy as np, torch
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
torch.set_num_threads(1)
import onnxruntime as ort
from oneshot_models.vision import Backbone
def t(path, x, reps=5):
    o = ort.SessionOptions(); o.intra_op_num_threads = 1; o.inter_op_num_threads = 1
    s = ort.InferenceSession(path, o, providers=["CPUExecutionProvider"])
    s.run(None, {"x": x})
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter(); s.run(None, {"x": x}); ts.append(time.perf_counter() - t0)
    return min(ts) * 1e3
for name, size, stage, batch in [("patch140_s7", 140, 7, 10), ("patch140_s5", 140, 5, 10),
                                 ("patch64_s5", (64, 64), 5, 50), ("patch64_s4", (64,64), 4, 50), ("patch64_s3", (64,64), 3, 50),
                                 ("patch48_s5", (48,48), 5, 50),
                                 ("img_full_s5", (376, 1241), 5, 1), ("img_half_s5", (188, 620), 5, 1),
                                 ("img_half_s3", (188, 620), 3, 1), ("img_quarter_s5", (94, 310), 5, 1)]:
    hw = size if isinstance(size, tuple) else (size, size)
    m = Backbone(hw, stage)
    x = torch.rand(batch, 3, *hw) * 255
    p = os.path.join(tempfile.gettempdir(), f"fb_{name}.onnx")
    torch.onnx.export(m, (x,), p, input_names=["x"], output_names=["f"], opset_version=17, dynamo=False)
    ms = t(p, x.numpy())
    out = m(x[:1]).shape
    print(f"{name}\tbatch {batch}\t{ms:.1f} ms\t{ms/batch:.2f} ms/item\tout {tuple(out)}", flush=True)
