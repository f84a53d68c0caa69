"""Train a descriptor with the triplet loss and batch-hard mining, then export it.

    python -m oneshot_models.train --arch edge-height --train TRAIN.seg --val VAL.seg --out edge.onnx

(`edge-height`: edge-v4, the default `models/edge.onnx`; `--arch edge`: edge-v3, `edge-v3.onnx`.)

Batches hold P objects x K views. Augmentation on the voxel grid: a random rotation about
z (nearest-neighbour resampling of the x-y plane), dropout of 0-10% of the occupied voxels,
and partial occlusion (voxels beyond a random vertical plane removed, up to ~30% of the
segment). Validation each epoch: descriptors of the validation segments, every segment of
drive 1 whose object is seen in drive 0 queries drive 0; top-1 and top-10 object retrieval.

`--class-weight W` (default 0: no head, the training exactly as without the option) adds an
auxiliary linear classifier (`ClassHead`) on the 64-d descriptor (`--class-head-on hidden`: on the
layer before it) that predicts each segment's
SemanticKITTI class (the segment files' `class` column); the loss becomes triplet + W x cross-entropy.
The head is used only in training: the export is the descriptor network alone (same inputs, output).
"""
import argparse
import json
import math
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import export as ex
from .data import concat
from .nets import ARCHS


def augment(v, rng, max_yaw_rad=math.pi / 8):
    """v: (B, 1, nz, ny, nx) float tensor; returns an augmented copy."""
    b = v.shape[0]
    yaw = torch.from_numpy(rng.uniform(-max_yaw_rad, max_yaw_rad, b).astype(np.float32))
    c, s = torch.cos(yaw), torch.sin(yaw)
    theta = torch.zeros(b, 3, 4)
    theta[:, 0, 0], theta[:, 0, 1] = c, -s
    theta[:, 1, 0], theta[:, 1, 1] = s, c
    theta[:, 2, 2] = 1.0
    grid = F.affine_grid(theta, v.shape, align_corners=False)
    out = F.grid_sample(v, grid, mode="nearest", align_corners=False)
    # Point dropout: 0-10% of the occupied voxels.
    p = torch.from_numpy(rng.uniform(0.0, 0.1, (b, 1, 1, 1, 1)).astype(np.float32))
    out = out * (torch.rand_like(out) >= p).float()
    # Partial occlusion on half of the batch: a vertical plane at a random direction cuts
    # off the part beyond 0.4-1.0 of the half-width.
    nz, ny, nx = v.shape[2:]
    ys = torch.linspace(-1, 1, ny).view(1, 1, 1, ny, 1)
    xs = torch.linspace(-1, 1, nx).view(1, 1, 1, 1, nx)
    a = torch.from_numpy(rng.uniform(0, 2 * math.pi, b).astype(np.float32)).view(b, 1, 1, 1, 1)
    d = torch.from_numpy(rng.uniform(0.4, 1.0, b).astype(np.float32)).view(b, 1, 1, 1, 1)
    on = torch.from_numpy((rng.random(b) < 0.5).astype(np.float32)).view(b, 1, 1, 1, 1)
    cut = ((torch.cos(a) * xs + torch.sin(a) * ys) > d).float() * on
    return out * (1.0 - cut)


def batch_hard_loss(emb, labels, margin):
    """Batch-hard triplet loss (Hermans et al.): per anchor the farthest positive and the
    nearest negative; margin > 0: hinge, margin 0: soft margin (softplus)."""
    d = torch.cdist(emb, emb)
    same = labels[:, None] == labels[None, :]
    pos = (d * same.float()).max(1).values
    neg = (d + same.float() * 1e3).min(1).values
    gap = pos - neg
    loss = F.relu(gap + margin) if margin > 0 else F.softplus(gap)
    return loss.mean(), (pos < neg).float().mean()


def batch_all_loss(emb, labels, margin):
    """Every valid (anchor, positive, negative) triplet of the batch, averaged; the
    warm-up before batch-hard mining (batch-hard from scratch collapses here)."""
    d = torch.cdist(emb, emb)
    same = labels[:, None] == labels[None, :]
    eye = torch.eye(len(labels), dtype=torch.bool)
    valid = (same & ~eye)[:, :, None] & (~same)[:, None, :]
    gap = d[:, :, None] - d[:, None, :]
    loss = F.relu(gap + margin) if margin > 0 else F.softplus(gap)
    pos = (d * same.float()).max(1).values
    neg = (d + same.float() * 1e3).min(1).values
    return loss[valid].mean(), (pos < neg).float().mean()


class ClassHead(nn.Module):
    """Auxiliary classifier: `classes` are the SemanticKITTI class ids of the training segments,
    in order; `labels(cls)` maps ids to indices (ids unseen in training: -1, ignored by the loss).
    `on` "descriptor": a linear layer on the 64-d output; "hidden": on the layer before it (the
    input of the network's `fc2`, read by a forward hook that `attach(model)` registers and
    `detach()` removes)."""

    def __init__(self, classes, dim=64, on="descriptor"):
        super().__init__()
        if on not in ("descriptor", "hidden"):
            raise ValueError(f"class head on {on!r}: 'descriptor' or 'hidden'")
        self.classes = np.asarray(classes, np.int64)
        self.on = on
        self.fc = nn.Linear(dim, len(self.classes))
        self._seen, self._hook = {}, None

    @classmethod
    def for_model(cls, classes, model, on="descriptor"):
        dim = model.fc2.out_features if on == "descriptor" else model.fc2.in_features
        head = cls(classes, dim, on)
        head.attach(model)
        return head

    def attach(self, model):
        if self.on == "hidden":
            self._hook = model.fc2.register_forward_hook(
                lambda m, inp, out: self._seen.__setitem__("x", inp[0]))

    def detach(self):
        if self._hook is not None:
            self._hook.remove()
            self._hook = None

    def features(self, emb):
        """What the head classifies for the forward pass that gave `emb`."""
        return self._seen.pop("x") if self.on == "hidden" else emb

    def labels(self, cls):
        cls = np.asarray(cls, np.int64)
        at = np.clip(np.searchsorted(self.classes, cls), 0, len(self.classes) - 1)
        return torch.from_numpy(np.where(self.classes[at] == cls, at, -1))

    def loss(self, x, target):
        """Cross-entropy (ignoring -1 targets) and the accuracy over the counted segments."""
        logits = self.fc(x)
        ok = target >= 0
        if not ok.any():
            return logits.sum() * 0.0, float("nan")
        ce = F.cross_entropy(logits, target, ignore_index=-1)
        return ce, (logits.argmax(1) == target)[ok].float().mean().item()


def train_step(model, opt, v, s, lab, lossf, margin, head=None, cls=None, class_weight=0.0):
    """One optimiser step of the triplet loss (plus `class_weight` x the head's cross-entropy
    when `head` is given); returns (loss, batch accuracy, class accuracy or nan)."""
    emb = model(v, s)
    loss, acc = lossf(emb, lab, margin)
    cacc = float("nan")
    if head is not None and class_weight > 0:
        ce, cacc = head.loss(head.features(emb), cls)
        loss = loss + class_weight * ce
    opt.zero_grad()
    loss.backward()
    opt.step()
    return loss, acc, cacc


def describe(model, seg, idx, batch=256):
    model.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(idx), batch):
            j = idx[i:i + batch]
            s = seg.scale_inputs(j, getattr(model, "scale_dims", 3))
            out.append(model(torch.from_numpy(seg.voxels(j)), torch.from_numpy(s)))
    return torch.cat(out).numpy()


def retrieval(model, seg, max_segments, rng):
    """Top-1 / top-10 object retrieval of drive-1 segments against drive-0 segments."""
    src = seg.source % 2
    idx = np.arange(seg.count)
    if len(idx) > max_segments:
        idx = np.sort(rng.choice(idx, max_segments, replace=False))
    m, q = idx[src[idx] == 0], idx[src[idx] == 1]
    q = q[np.isin(seg.object[q], seg.object[m])]
    if len(m) == 0 or len(q) == 0:
        return {"top1": float("nan"), "top10": float("nan"), "queries": 0}
    dm, dq = describe(model, seg, m), describe(model, seg, q)
    dist = ((dq[:, None, :] - dm[None, :, :]) ** 2).sum(-1)
    nn = np.argsort(dist, axis=1)[:, :10]
    hit = seg.object[m][nn] == seg.object[q][:, None]
    return {"top1": float(hit[:, 0].mean()), "top10": float(hit.any(1).mean()),
            "queries": int(len(q))}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--arch", choices=sorted(ARCHS), required=True)
    ap.add_argument("--train", nargs="+", required=True, help="segment files (objects never shared across files)")
    ap.add_argument("--val", nargs="+", required=True,
                    help="validation segment files, each its own world; the mean top-10 selects the epoch")
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--steps-per-epoch", type=int, default=400)
    ap.add_argument("--p", type=int, default=16)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--margin", type=float, default=0.0, help="0 = soft margin")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--warmup-epochs", type=int, default=2,
                    help="epochs of batch-all triplets before batch-hard mining")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--val-segments", type=int, default=4000)
    ap.add_argument("--time-limit-s", type=float, default=0, help="stop training after this (0 = none)")
    ap.add_argument("--cosine", action="store_true",
                    help="cosine decay of the learning rate to 5%% over epochs x steps-per-epoch")
    ap.add_argument("--class-weight", type=float, default=0.0,
                    help="weight of an auxiliary class head's cross-entropy on the descriptor "
                         "(training only, not exported; 0 = no head)")
    ap.add_argument("--class-head-on", choices=["descriptor", "hidden"], default="descriptor",
                    help="the class head reads the descriptor or the layer before it")
    a = ap.parse_args(argv)
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(a.seed)
    tr = concat(a.train)
    vas = [concat([v]) for v in a.val]
    objs, inv, counts = np.unique(tr.object, return_inverse=True, return_counts=True)
    views = [[] for _ in objs]
    for i, o in enumerate(inv):
        views[o].append(i)
    views = [np.array(v) for v in views]
    usable = np.nonzero(counts >= 2)[0]
    model = ARCHS[a.arch]()
    head, params = None, list(model.parameters())
    if a.class_weight > 0:
        # Its own RNG stream: the network's initialisation and the augmentation's torch draws
        # stay those of the run without the head.
        with torch.random.fork_rng():
            torch.manual_seed(a.seed + 1000)
            head = ClassHead.for_model(np.unique(tr.cls[np.isin(inv, usable)]), model, a.class_head_on)
        params += list(head.parameters())
    opt = torch.optim.Adam(params, lr=a.lr)
    total_steps = a.epochs * a.steps_per_epoch
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda i: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(i, total_steps) / total_steps))
        if a.cosine else 1.0)
    log = []
    t0 = time.time()
    stop = False
    best = (-1.0, None, -1)
    for epoch in range(a.epochs):
        model.train()
        losses, accs, caccs = [], [], []
        if head is not None:
            head.train()
        for step in range(a.steps_per_epoch):
            ob = rng.choice(usable, a.p, replace=False)
            idx = np.concatenate([rng.choice(views[o], a.k, replace=len(views[o]) < a.k) for o in ob])
            lab = torch.from_numpy(np.repeat(np.arange(a.p), a.k))
            v = augment(torch.from_numpy(tr.voxels(idx)), rng)
            s = torch.from_numpy(tr.scale_inputs(idx, model.scale_dims))
            lossf = batch_all_loss if epoch < a.warmup_epochs else batch_hard_loss
            cls = head.labels(tr.cls[idx]) if head is not None else None
            loss, acc, cacc = train_step(model, opt, v, s, lab, lossf, a.margin, head, cls, a.class_weight)
            sched.step()
            losses.append(loss.item())
            accs.append(acc.item())
            caccs.append(cacc)
            if a.time_limit_s and time.time() - t0 > a.time_limit_s:
                stop = True
                break
        rs = [retrieval(model, va, a.val_segments, np.random.default_rng(1)) for va in vas]
        r = {"top1": float(np.mean([x["top1"] for x in rs])),
             "top10": float(np.mean([x["top10"] for x in rs])),
             "queries": int(sum(x["queries"] for x in rs))}
        if len(rs) > 1:
            r["per_file"] = rs
        e = {"epoch": epoch, "steps": len(losses), "loss": float(np.mean(losses)),
             "batch_acc": float(np.mean(accs)), "lr": opt.param_groups[0]["lr"], "val": r,
             "elapsed_s": time.time() - t0}
        if head is not None:
            e["class_acc"] = float(np.nanmean(caccs)) if np.isfinite(caccs).any() else float("nan")
        log.append(e)
        print(json.dumps(e), flush=True)
        if r["top10"] > best[0]:
            best = (r["top10"], {k: t.clone() for k, t in model.state_dict().items()}, epoch)
        if stop:
            break
    # The epoch with the best validation top-10 retrieval is exported.
    model.load_state_dict(best[1])
    if head is not None:
        head.detach()
    sha = ex.export(model, a.out)
    ex.write_fixture(model, a.out.removesuffix(".onnx") + ".fixture.json")
    va = vas[0]
    vb = va.voxels(np.arange(min(64, va.count)))
    diff = ex.parity(model, a.out, vb, va.scale_inputs(np.arange(len(vb)), model.scale_dims))
    summary = {"arch": a.arch, "model_id": model.model_id, "onnx": a.out, "sha256": sha,
               "parity_max_abs_diff": diff, "train": a.train, "val": a.val,
               "train_segments": int(tr.count), "train_objects": int(len(usable)),
               "val_segments": [int(v.count) for v in vas], "args": vars(a), "epochs": log,
               "exported_epoch": best[2], "exported_val_top10": best[0]}
    if head is not None:
        summary["class_head"] = {"classes": head.classes.tolist(), "weight": a.class_weight,
                                 "on": head.on, "exported": False}
    with open(a.out + ".train.json", "w") as f:
        json.dump(summary, f, indent=1)
    print(json.dumps({k: summary[k] for k in ["sha256", "parity_max_abs_diff"]}))
    if diff > 1e-4:
        raise SystemExit(f"parity check failed: max |torch - ort| = {diff}")


if __name__ == "__main__":
    main()
