#!/usr/bin/env python3
"""Probe (issue #3): can a learned judge of cluster pairs make fragment merging safe?

Not part of the build or of `make test`; needs numpy and scikit-learn in any Python
environment (`python3 -m venv V && V/bin/pip install numpy scikit-learn`).

1. Dump the cluster pairs the merging would join, with their shapes and the oracle's
   answer (same object or class?), for a training drive and the drives to judge
   (`segment::breakdown::merge_pairs_dump`, an ignored test):
     SEG_MERGE_DUMP=/abs/pairs.csv SEG_BREAKDOWN_SEQ=/abs/seq SEG_BREAKDOWN_CONFIG=/abs/cfg.json \
       cargo test --release -p oneshot --lib segment::breakdown::merge_pairs_dump -- --ignored
2. `merge_judge_probe.py fit TRAIN.csv MODEL.pkl [balanced]`: a gradient-boosted classifier.
3. `merge_judge_probe.py allow MODEL.pkl PAIRS.csv THRESHOLD OUT.txt`: the pairs it lets
   merge (`frame,label_a,label_b`).
4. Score the merging with only those pairs (`segment::breakdown::merge_pairs_apply`,
   `SEG_MERGE_ALLOWED=OUT.txt`, the same sequence and config).
"""
import os
import pickle
import sys

import numpy as np


def load(path):
    """Features of each dumped pair (larger cluster first) and the oracle's answer."""
    a = np.loadtxt(path, delimiter=",", ndmin=2)
    frame, la, lb, same, dist = a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4]
    A, B = a[:, 5:17], a[:, 17:29]
    swap = B[:, 0] > A[:, 0]
    A, B = np.where(swap[:, None], B, A), np.where(swap[:, None], A, B)
    centroid = np.linalg.norm(A[:, 1:4] - B[:, 1:4], axis=1)
    horizontal = np.linalg.norm(A[:, 1:3] - B[:, 1:3], axis=1)
    # log cells, centroid z, mean range, eigenvalue ratios, sqrt(l1), |z| of normal and
    # of main axis, z extent, lowest z (the map position, x and y, is left out)
    keep = [0, 3, 4, 5, 6, 7, 8, 9, 10, 11]
    X = np.column_stack(
        [
            dist,
            A[:, keep],
            B[:, keep],
            centroid,
            horizontal,
            np.abs(A[:, 3] - B[:, 3]),
            np.abs(A[:, 4] - B[:, 4]),
            A[:, 0] - B[:, 0],
        ]
    )
    # MERGE_JUDGE_FEATURES: "contact" adds the closest cells' range difference (also
    # relative to the nearer cluster's mean range) and whether they lie in different rows;
    # "contact+intensity" also both clusters' mean intensity.
    extra = os.environ.get("MERGE_JUDGE_FEATURES", "")
    if extra.startswith("contact"):
        dr, vertical = a[:, 31], a[:, 32]
        X = np.column_stack([X, dr, dr / np.maximum(np.minimum(A[:, 4], B[:, 4]), 1e-3), vertical])
    if extra == "contact+intensity":
        ia = np.where(swap, a[:, 34], a[:, 33])
        ib = np.where(swap, a[:, 33], a[:, 34])
        X = np.column_stack([X, ia, ib, np.abs(ia - ib)])
    return X, same, frame, la, lb


def main():
    cmd = sys.argv[1]
    if cmd == "fit":
        from sklearn.ensemble import HistGradientBoostingClassifier

        X, y, *_ = load(sys.argv[2])
        known = y >= 0
        clf = HistGradientBoostingClassifier(
            max_iter=200,
            max_depth=5,
            learning_rate=0.1,
            random_state=0,
            class_weight="balanced" if sys.argv[4:] == ["balanced"] else None,
        )
        clf.fit(X[known], y[known])
        with open(sys.argv[3], "wb") as f:
            pickle.dump(clf, f)
    elif cmd == "allow":
        with open(sys.argv[2], "rb") as f:
            clf = pickle.load(f)
        X, _, frame, la, lb = load(sys.argv[3])
        p = clf.predict_proba(X)[:, 1]
        with open(sys.argv[5], "w") as f:
            for i in np.nonzero(p > float(sys.argv[4]))[0]:
                f.write(f"{int(frame[i])},{int(la[i])},{int(lb[i])}\n")
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
