"""The fused LiDAR-vision segment descriptor (OneShot's second contribution) and its two
baselines of the same output size.

    python -m oneshot_models.fusion --train TRAIN.seg --train-patches TRAIN.patch \
        --val VAL.seg --val-patches VAL.patch --out-dir .

Networks (all output `descriptor` (B, 64), compared by Euclidean distance):
- `fused`: inputs `voxels` (B, 1, 16, 32, 32), `scales` (B, W), `patches` (B, 3, S, S)
  RGB 0-255. The LiDAR branch is the convolution trunk of the edge model given by `--edge`
  (default `edge.onnx`, frozen; `LidarTrunk` builds the net its metadata names: edge-v2 and
  edge-v3 are `EdgeNet` with W = 3 scales, edge-v4 is `EdgeHeightNet` with W = 5, the
  extent then z_min, z_max), flattened (768) with the W scales; the image branch is
  EfficientNet-Lite0 (ImageNet, frozen) up to stage 5 under a NetVLAD layer trained here
  (256); both concatenated, dense 256 (BatchNorm, ReLU), dense 64. The shipped
  fused.onnx / lidar.onnx / vision.onnx were trained on edge-v2's trunk (W = 3; see
  models/fused.md).
- `lidar`: the same LiDAR features, dense 256, dense 64 (inputs `voxels`, `scales` of the
  trunk's width W: the Rust `OnnxDescriber` loads it).
- `vision`: the same image branch, dense 256, dense 64 (input `patches`).

Training: the backbones are frozen, so their features are computed once per segment and
only the heads (NetVLAD, dense layers) are trained on them: P objects x K views batches of
in-view segments, soft-margin triplets, batch-all warm-up then batch-hard mining (as
train.py). No augmentation (features are precomputed). The epoch with the best validation
top-10 retrieval (drive 1 against drive 0, in-view segments) is exported.
"""
import argparse
import hashlib
import json
import time

import numpy as np
import onnx
import torch
from torch import nn
import torch.nn.functional as F

from .graph import conv3d_as_conv2d, unfolded_initializers
from .data import Patches, Segments
from .nets import SCALE_NAMES, EdgeHeightNet, EdgeNet
from .train import batch_all_loss, batch_hard_loss
from .vision import Backbone, NetVLAD

DIM = 64
TRUNK_FEATURES = 24 * 2 * 4 * 4
STAGE = 5
# The edge models whose trunk a fused family can use, by `oneshot.model_id`.
TRUNK_NETS = {"edge-v2": EdgeNet, "edge-v3": EdgeNet, "edge-v4": EdgeHeightNet}


def lidar_features(scale_dims=3):
    """Width of the LiDAR features: the flattened trunk (768) and the scales."""
    return TRUNK_FEATURES + scale_dims


def trunk_net(model, path="edge model"):
    """The network class of an exported edge model (`onnx.ModelProto`) from its metadata:
    `oneshot.model_id` in TRUNK_NETS, its `scales` width (the graph input's last axis)
    that of the class and named by `oneshot.scales` (optional for width 3), as the Rust
    loader checks it."""
    meta = {p.key: p.value for p in model.metadata_props}
    mid = meta.get("oneshot.model_id")
    if mid not in TRUNK_NETS:
        raise ValueError(f"{path}: oneshot.model_id {mid!r} is not a known edge trunk "
                         f"({', '.join(TRUNK_NETS)})")
    cls = TRUNK_NETS[mid]
    dims = [i for i in model.graph.input if i.name == "scales"]
    if not dims:
        raise ValueError(f"{path}: no 'scales' input")
    width = dims[0].type.tensor_type.shape.dim[-1].dim_value
    names = meta.get("oneshot.scales", SCALE_NAMES[3] if width == 3 else None)
    if width != cls.scale_dims or names != SCALE_NAMES.get(width):
        raise ValueError(f"{path}: {mid} has 'scales' of width {width} named {names!r}, "
                         f"{cls.__name__} takes {cls.scale_dims} ({SCALE_NAMES[cls.scale_dims]})")
    return cls


class LidarTrunk(nn.Module):
    """An edge model's convolutions (frozen): flattened features and the scales
    (B, 768 + scale_dims). From `edge_onnx`, the net its metadata names (`trunk_net`) with
    its weights; without a file, an untrained `EdgeNet` (3 scales)."""

    def __init__(self, edge_onnx=None):
        super().__init__()
        self.model_id, self.sha256 = None, None
        if edge_onnx:
            m = onnx.load(edge_onnx)
            e = trunk_net(m, edge_onnx)()
            # A folded file (graph.py) gives back its 3-D weights.
            sd = {k: torch.from_numpy(v.copy()) for k, v in unfolded_initializers(m).items()}
            e.load_state_dict(sd)
            self.model_id = {p.key: p.value for p in m.metadata_props}["oneshot.model_id"]
            with open(edge_onnx, "rb") as f:
                self.sha256 = hashlib.sha256(f.read()).hexdigest()
        else:
            e = EdgeNet()
        self.scale_dims = e.scale_dims
        self.c1, self.c2, self.c3 = e.c1, e.c2, e.c3
        for p in self.parameters():
            p.requires_grad_(False)
        self.eval()

    def train(self, mode=True):
        return super().train(False)

    def forward(self, voxels, scales):
        x = F.relu(self.c1(voxels))
        x = F.relu(self.c2(x))
        x = F.max_pool3d(F.relu(self.c3(x)), 2)
        return torch.cat([x.flatten(1), scales], 1)


class Head(nn.Module):
    """Trainable part: NetVLAD over the image feature map (when `vision`), concatenated
    with the LiDAR features (when `lidar`), dense 256 (BatchNorm, ReLU), dense 64."""

    def __init__(self, lidar, vision, channels, clusters=16, vlad_dim=256, scale_dims=3):
        super().__init__()
        self.lidar, self.vision = lidar, vision
        n = 0
        if vision:
            self.vlad = NetVLAD(channels, clusters, vlad_dim)
            n += vlad_dim
        if lidar:
            n += lidar_features(scale_dims)
        self.fc1 = nn.Linear(n, 256)
        self.bn = nn.BatchNorm1d(256)
        self.fc2 = nn.Linear(256, DIM)

    def forward(self, lidar_f=None, image_f=None):
        parts = []
        if self.lidar:
            parts.append(lidar_f)
        if self.vision:
            parts.append(self.vlad(image_f))
        x = torch.cat(parts, 1) if len(parts) > 1 else parts[0]
        return self.fc2(F.relu(self.bn(self.fc1(x))))


class Full(nn.Module):
    """Frozen backbones + a trained head: what is exported."""

    model_ids = {"fused": "fused-v1", "lidar": "fusion-lidar-v1", "vision": "fusion-vision-v1"}

    def __init__(self, kind, head, trunk, backbone):
        super().__init__()
        self.kind, self.head = kind, head
        self.model_id = self.model_ids[kind]
        self.trunk = trunk if kind != "vision" else None
        self.backbone = backbone if kind != "lidar" else None

    def inputs(self):
        return {"fused": ["voxels", "scales", "patches"], "lidar": ["voxels", "scales"],
                "vision": ["patches"]}[self.kind]

    def forward(self, *args):
        a = dict(zip(self.inputs(), args))
        lf = self.trunk(a["voxels"], a["scales"]) if self.trunk is not None else None
        im = self.backbone(a["patches"]) if self.backbone is not None else None
        return self.head(lf, im)


def export(full, path, patch_size):
    full.eval()
    width = full.trunk.scale_dims if full.trunk is not None else 3
    ex = {"voxels": torch.zeros(2, 1, 16, 32, 32), "scales": torch.ones(2, width),
          "patches": torch.full((2, 3, patch_size, patch_size), 128.0)}
    names = full.inputs()
    dyn = {n: {0: "batch"} for n in names + ["descriptor"]}
    torch.onnx.export(full, tuple(ex[n] for n in names), path, input_names=names,
                      output_names=["descriptor"], dynamic_axes=dyn, opset_version=17,
                      dynamo=False)
    m = onnx.load(path)
    meta = {"oneshot.model_id": full.model_id, "oneshot.descriptor_dim": str(DIM),
            "oneshot.grid": "32x32x16", "oneshot.voxel_m": "0.1",
            "oneshot.patch_size": str(patch_size), "oneshot.inputs": ",".join(names)}
    if "scales" in names and width != 3:
        meta["oneshot.scales"] = SCALE_NAMES[width]
    if full.trunk is not None and full.trunk.model_id:
        meta["oneshot.lidar_trunk"] = full.trunk.model_id
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    # The LiDAR trunk is edge's: its 3-D convolutions folded into 2-D ones (graph.py;
    # 12 segments through fused.onnx 8.9 -> 7.3 ms, one thread). No-op for vision.onnx.
    conv3d_as_conv2d(m)
    onnx.checker.check_model(m)
    onnx.save(m, path)
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def parity(full, path, feeds):
    import onnxruntime as ort
    full.eval()
    with torch.no_grad():
        ref = full(*[torch.from_numpy(feeds[n]) for n in full.inputs()]).numpy()
    o = ort.SessionOptions()
    o.intra_op_num_threads = 1
    s = ort.InferenceSession(path, o, providers=["CPUExecutionProvider"])
    got = s.run(["descriptor"], {n: feeds[n] for n in full.inputs()})[0]
    return float(np.abs(ref - got).max())


def fixture_patch(size):
    """The known patch of the Rust test (daemon/src/describe/fused.rs): pixel (r, c) is
    RGB ((3 r) mod 256, (5 c) mod 256, (7 (r + c)) mod 256); (1, 3, S, S) float32."""
    r, c = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    rgb = np.stack([(3 * r) % 256, (5 * c) % 256, (7 * (r + c)) % 256]).astype(np.float32)
    return rgb[None]


def write_fixture(full, path, patch_size):
    """torch's descriptor of the box fixture (export.box_fixture) with the fixture patch."""
    from .export import box_fixture
    v, sc = box_fixture(full.trunk.scale_dims if full.trunk is not None else 3)
    feeds = {"voxels": v, "scales": sc, "patches": fixture_patch(patch_size)}
    full.eval()
    with torch.no_grad():
        d = full(*[torch.from_numpy(feeds[n]) for n in full.inputs()]).numpy()[0]
    with open(path, "w") as f:
        json.dump({"input": "box 2.0x1.0x0.8 m (see export.box_fixture) and fixture_patch",
                   "inputs": full.inputs(), "descriptor": [float(x) for x in d]}, f)


class Features:
    """Frozen features of the in-view segments of one file: `lidar` (M, 771) and `image`
    (M, C, h, w), with `object`, `source` of each."""

    def __init__(self, seg, pat, trunk, backbone, batch=128):
        self.idx = np.nonzero(pat.in_view)[0]
        self.object, self.source = seg.object[self.idx], seg.source[self.idx]
        lf, im = [], []
        with torch.no_grad():
            for i in range(0, len(self.idx), batch):
                j = self.idx[i:i + batch]
                sc = seg.scale_inputs(j, trunk.scale_dims)
                lf.append(trunk(torch.from_numpy(seg.voxels(j)), torch.from_numpy(sc)))
                im.append(backbone(torch.from_numpy(pat.chw(j))))
        self.lidar, self.image = torch.cat(lf), torch.cat(im)


def describe(head, f, rows, batch=512):
    head.eval()
    with torch.no_grad():
        return torch.cat([head(f.lidar[rows[i:i + batch]], f.image[rows[i:i + batch]])
                          for i in range(0, len(rows), batch)]).numpy()


def pr_auc(dist, same, bins=1000):
    """Area under the precision-recall curve over the distance threshold, as the Rust
    protocol (`daemon/src/describe/retrieval.rs`) computes it."""
    d = np.sqrt(np.maximum(dist, 0))
    dmax = max(float(d.max()), 1e-12)
    b = np.minimum(np.ceil(d / dmax * (bins - 1)).astype(np.int64), bins - 1)
    pos = np.bincount(b[same], minlength=bins).cumsum()
    neg = np.bincount(b[~same], minlength=bins).cumsum()
    if pos[-1] == 0:
        return 0.0
    rec = pos / pos[-1]
    prec = np.where(pos + neg > 0, pos / np.maximum(pos + neg, 1), 1.0)
    r0 = np.concatenate([[0.0], rec[:-1]])
    p0 = np.concatenate([[1.0], prec[:-1]])
    return float(((rec - r0) * 0.5 * (prec + p0)).sum())


def retrieval(head, f):
    """AUC (all pairs) and top-1 / top-10 object retrieval of drive-1 in-view segments
    against drive 0."""
    src = f.source % 2
    m, q = np.nonzero(src == 0)[0], np.nonzero(src == 1)[0]
    if len(m) == 0 or len(q) == 0:
        return {"auc": float("nan"), "top1": float("nan"), "top10": float("nan"), "queries": 0}
    dm, dq = describe(head, f, m), describe(head, f, q)
    dist = ((dq[:, None, :] - dm[None, :, :]) ** 2).sum(-1)
    same = f.object[q][:, None] == f.object[m][None, :]
    auc = pr_auc(dist, same)
    has = same.any(1)
    nn_ = np.argsort(dist[has], axis=1)[:, :10]
    hit = f.object[m][nn_] == f.object[q][has][:, None]
    return {"auc": auc, "top1": float(hit[:, 0].mean()), "top10": float(hit.any(1).mean()),
            "queries": int(has.sum())}


def init_from(fused, lidar, vision=None):
    """Starts the fused head at the LiDAR head (its dense layers; the image columns of
    fc1 at zero) and, when given, the vision head's NetVLAD: the fused descriptor begins
    as the LiDAR-only one and training adds what the image tells."""
    with torch.no_grad():
        n = lidar.fc1.weight.shape[1]
        fused.fc1.weight.zero_()
        fused.fc1.weight[:, :n] = lidar.fc1.weight
        fused.fc1.bias.copy_(lidar.fc1.bias)
        fused.bn.load_state_dict(lidar.bn.state_dict())
        fused.fc2.load_state_dict(lidar.fc2.state_dict())
        if vision is not None:
            fused.vlad.load_state_dict(vision.vlad.state_dict())


def train_head(kind, tr, va, channels, a, log_prefix="", init=None, scale_dims=3):
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    head = Head(kind != "vision", kind != "lidar", channels, scale_dims=scale_dims)
    if init is not None:
        init_from(head, *init)
    opt = torch.optim.Adam(head.parameters(), lr=a.lr, weight_decay=1e-4)
    objs, inv, counts = np.unique(tr.object, return_inverse=True, return_counts=True)
    views = [np.nonzero(inv == o)[0] for o in range(len(objs))]
    usable = np.nonzero(counts >= 2)[0]
    best, log = (-1.0, None, -1), []
    t0 = time.time()
    for epoch in range(a.epochs):
        head.train()
        losses = []
        for _ in range(a.steps_per_epoch):
            ob = rng.choice(usable, min(a.p, len(usable)), replace=False)
            rows = np.concatenate([rng.choice(views[o], a.k, replace=len(views[o]) < a.k)
                                   for o in ob])
            lab = torch.from_numpy(np.repeat(np.arange(len(ob)), a.k))
            lf, im = tr.lidar[rows], tr.image[rows]
            if a.feature_dropout > 0:
                lf = F.dropout(lf, a.feature_dropout)
            lossf = batch_all_loss if epoch < a.warmup_epochs else batch_hard_loss
            loss, _ = lossf(head(lf, im), lab, 0.0)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        r = retrieval(head, va)
        e = {"kind": kind, "epoch": epoch, "loss": float(np.mean(losses)), "val": r,
             "elapsed_s": time.time() - t0}
        log.append(e)
        print(log_prefix + json.dumps(e), flush=True)
        if r[a.select] > best[0]:
            best = (r[a.select], {k: t.clone() for k, t in head.state_dict().items()}, epoch)
    head.load_state_dict(best[1])
    head.eval()
    return head, log, best


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", nargs="+", required=True)
    ap.add_argument("--train-patches", nargs="+", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--val-patches", required=True)
    ap.add_argument("--edge", default="edge.onnx",
                    help="the edge model whose frozen trunk is the LiDAR branch (edge-v2/v3/v4)")
    ap.add_argument("--out-dir", default=".")
    ap.add_argument("--kinds", nargs="+", default=["lidar", "vision", "fused"])
    ap.add_argument("--fused-epochs", type=int, default=12)
    ap.add_argument("--fused-lr", type=float, default=1e-3)
    ap.add_argument("--no-init", action="store_true",
                    help="train the fused head from scratch instead of from the baselines")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--steps-per-epoch", type=int, default=100)
    ap.add_argument("--warmup-epochs", type=int, default=10)
    ap.add_argument("--p", type=int, default=16)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--feature-dropout", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--select", choices=["auc", "top10"], default="auc",
                    help="validation score that picks the exported epoch")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    trunk = LidarTrunk(a.edge)
    t0 = time.time()
    feats, size = [], None
    for sp, pp in zip(a.train, a.train_patches):
        seg, pat = Segments(sp), Patches(pp)
        size = pat.size
        backbone = Backbone((size, size), STAGE)
        feats.append(Features(seg, pat, trunk, backbone))
    # Object ids are per file: offset them so files never share ids.
    off = 0
    for f in feats:
        f.object = f.object.astype(np.int64) + off
        off = int(f.object.max()) + 1 if len(f.object) else off
    tr = feats[0]
    if len(feats) > 1:
        tr.lidar = torch.cat([f.lidar for f in feats])
        tr.image = torch.cat([f.image for f in feats])
        tr.object = np.concatenate([f.object for f in feats])
        tr.source = np.concatenate([f.source for f in feats])
    vseg, vpat = Segments(a.val), Patches(a.val_patches)
    if vpat.size != size:
        raise SystemExit(f"validation patches are {vpat.size} px, training {size}")
    va = Features(vseg, vpat, trunk, backbone)
    print(json.dumps({"features_s": time.time() - t0, "train_in_view": len(tr.object),
                      "val_in_view": len(va.object)}), flush=True)
    summary, heads = {}, {}
    for kind in a.kinds:
        init = None
        if kind == "fused" and not a.no_init:
            if "lidar" not in heads or "vision" not in heads:
                raise SystemExit("the fused head starts from the baselines: train lidar and vision first")
            init = (heads["lidar"], heads["vision"])
            fa = argparse.Namespace(**{**vars(a), "epochs": a.fused_epochs, "warmup_epochs": 0,
                                       "lr": a.fused_lr})
            head, log, best = train_head(kind, tr, va, backbone.channels, fa, init=init,
                                         scale_dims=trunk.scale_dims)
        else:
            head, log, best = train_head(kind, tr, va, backbone.channels, a,
                                         scale_dims=trunk.scale_dims)
        heads[kind] = head
        full = Full(kind, head, trunk, backbone)
        path = f"{a.out_dir}/{kind}.onnx"
        sha = export(full, path, size)
        write_fixture(full, f"{a.out_dir}/{kind}.fixture.json", size)
        n = min(32, len(va.idx))
        feeds = {"voxels": vseg.voxels(va.idx[:n]),
                 "scales": vseg.scale_inputs(va.idx[:n], trunk.scale_dims),
                 "patches": vpat.chw(va.idx[:n])}
        diff = parity(full, path, feeds)
        summary[kind] = {"model_id": full.model_id, "onnx": path, "sha256": sha,
                         "parity_max_abs_diff": diff, "exported_epoch": best[2],
                         "exported_val_" + a.select: best[0], "epochs": log}
        print(json.dumps({kind: {k: summary[kind][k] for k in
                                 ["sha256", "parity_max_abs_diff", "exported_epoch",
                                  "exported_val_" + a.select]}}), flush=True)
        if diff > 1e-3:
            raise SystemExit(f"{kind}: parity check failed: max |torch - ort| = {diff}")
    info = {"args": vars(a),
            "trunk": {"file": a.edge, "model_id": trunk.model_id, "sha256": trunk.sha256,
                      "scale_dims": trunk.scale_dims},
            "train_in_view": int(len(tr.object)),
            "train_objects": int(len(np.unique(tr.object))),
            "val_in_view": int(len(va.object)), "patch_size": size, "stage": STAGE,
            "models": summary}
    with open(f"{a.out_dir}/fusion.train.json", "w") as f:
        json.dump(info, f, indent=1)


if __name__ == "__main__":
    main()
