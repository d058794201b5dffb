#!/usr/bin/python3
"""Compare the frame data of two culm result files.

usage: compare_results.py A/result.h5 B/result.h5 [--rtol 1e-12]

Every dataset under /frames, /curve and /series must have the same shape in both files
and agree to the relative tolerance (|a - b| <= rtol * max(|a|, |b|, scale), where scale
is the largest magnitude of that dataset, so values that pass through zero are judged on
the dataset's scale). Exit 0 when they agree, 1 otherwise, printing the worst mismatch.
"""
import argparse
import sys

import h5py
import numpy as np


def datasets(f):
    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and name.split("/")[0] in ("frames", "curve", "series"):
            out[name] = obj[()]

    f.visititems(visit)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--rtol", type=float, default=1e-12)
    args = ap.parse_args()
    with h5py.File(args.a, "r") as fa, h5py.File(args.b, "r") as fb:
        da, db = datasets(fa), datasets(fb)
    if set(da) != set(db):
        print("datasets differ:", sorted(set(da) ^ set(db)))
        return 1
    worst, where = 0.0, ""
    for name in sorted(da):
        a, b = np.asarray(da[name], dtype=float), np.asarray(db[name], dtype=float)
        if a.shape != b.shape:
            print("shape of %s differs: %s vs %s" % (name, a.shape, b.shape))
            return 1
        scale = max(np.max(np.abs(a)) if a.size else 0.0, 1e-300)
        rel = np.max(np.abs(a - b)) / scale if a.size else 0.0
        if rel > worst:
            worst, where = rel, name
    print("%d datasets, largest relative difference %.3g (%s)" % (len(da), worst, where or "-"))
    return 0 if worst <= args.rtol else 1


if __name__ == "__main__":
    sys.exit(main())
