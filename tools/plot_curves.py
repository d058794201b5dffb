#!/usr/bin/python3
"""Plot force-deflection curves of culm bend runs into one PNG.

Usage:
    plot_curves.py OUT.png INPUT [INPUT ...] [--label NAME ...] [--title TEXT]

INPUT is a run directory (uses DIR/result.h5, else DIR/curve.csv), a result.h5 file
(reads /curve/deflection in m and /curve/force in N) or a curve.csv file (columns
deflection_mm,force_N). Give one --label per input, in order, to name the legend entries;
otherwise each curve is named after its run directory (or file name). Each curve's F_B is
marked and written in the legend: for a result.h5 the run's own (attributes F_max_N and
deflection_at_max_mm), for a curve.csv the maximum of the centred moving average over
--smoothing mm of travel (default 0.1 mm, as `culm bend`; 0 marks the raw maximum).

Run with Debian's /usr/bin/python3, which has python3-h5py and python3-matplotlib.
"""
import argparse
import csv
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_h5(path):
    """Curve of a result.h5, and the run's own F_B and its deflection (None if absent)."""
    import h5py

    with h5py.File(path, "r") as f:
        if "curve" not in f:
            raise ValueError("%s has no /curve group (not a bend run?)" % path)
        deflection_mm = [1e3 * x for x in f["curve/deflection"][()]]
        force_n = list(f["curve/force"][()])
        fb = None
        if "F_max_N" in f.attrs and "deflection_at_max_mm" in f.attrs:
            fb = (float(f.attrs["F_max_N"]), float(f.attrs["deflection_at_max_mm"]))
    return deflection_mm, force_n, fb


def read_csv(path):
    deflection_mm, force_n = [], []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = {"deflection_mm", "force_N"} - set(reader.fieldnames or [])
        if missing:
            raise ValueError("%s lacks column(s) %s" % (path, ", ".join(sorted(missing))))
        for row in reader:
            deflection_mm.append(float(row["deflection_mm"]))
            force_n.append(float(row["force_N"]))
    return deflection_mm, force_n, None


def resolve(path):
    """The file to read for an input, and a default label."""
    if os.path.isdir(path):
        for name in ("result.h5", "curve.csv"):
            candidate = os.path.join(path, name)
            if os.path.isfile(candidate):
                return candidate, os.path.basename(os.path.normpath(path))
        raise ValueError("%s holds neither result.h5 nor curve.csv" % path)
    if not os.path.isfile(path):
        raise ValueError("no such file or directory: %s" % path)
    base = os.path.basename(path)
    if base in ("result.h5", "curve.csv"):
        # Every run names its files alike: the run directory says which run it is.
        parent = os.path.basename(os.path.dirname(os.path.abspath(path)))
        return path, parent or base
    return path, os.path.splitext(base)[0]


def read_curve(path):
    if path.endswith(".csv"):
        return read_csv(path)
    return read_h5(path)


def f_b(d, f, smoothing_mm):
    """F_B and its deflection: maximum of the centred moving average of window
    round(smoothing / spacing) + 1 samples, truncated at the ends (as culm bend does)."""
    n = len(f)
    spacing = (d[-1] - d[0]) / (n - 1) if n > 1 else 0.0
    window = int(round(smoothing_mm / spacing)) + 1 if spacing > 0 else 1
    h = max(0, window // 2)
    best, at = None, 0
    for k in range(n):
        a, b = max(0, k - h), min(n - 1, k + h)
        s = sum(f[a:b + 1]) / (b - a + 1)
        if best is None or s > best:
            best, at = s, k
    return best, d[at]


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="PNG to write")
    ap.add_argument("inputs", nargs="+", help="run directories, result.h5 or curve.csv files")
    ap.add_argument("--label", action="append", default=[],
                    help="legend name for the next input (repeat, in input order)")
    ap.add_argument("--title", default="Bending: force vs deflection")
    ap.add_argument("--smoothing", type=float, default=0.1,
                    help="moving-average window for F_B in mm of travel (default 0.1)")
    args = ap.parse_intermixed_args(argv[1:])
    if args.label and len(args.label) != len(args.inputs):
        ap.error("give one --label per input (%d labels, %d inputs)"
                 % (len(args.label), len(args.inputs)))

    fig, ax = plt.subplots(figsize=(7, 4.8), dpi=120)
    for k, item in enumerate(args.inputs):
        try:
            path, default_label = resolve(item)
            d, f, fb_run = read_curve(path)
        except (OSError, ValueError, KeyError) as e:
            print("plot_curves: %s" % e, file=sys.stderr)
            return 1
        label = args.label[k] if args.label else default_label
        if not f:
            print("plot_curves: %s: empty curve" % path, file=sys.stderr)
            return 1
        # a result.h5 carries the run's own F_B (over the stroke only); a CSV is smoothed here
        fb, wb = fb_run if fb_run is not None else f_b(d, f, args.smoothing)
        print("plot_curves: %s: F_B = %.6g N at %.6g mm" % (label, fb, wb))
        line, = ax.plot(d, f, lw=1.6,
                        label="%s (F$_B$ = %.4g N at %.3g mm)" % (label, fb, wb))
        ax.plot([wb], [fb], marker="o", ms=7, mfc="none", mew=1.8, color=line.get_color())
        ax.annotate("%.4g N" % fb, (wb, fb), textcoords="offset points",
                    xytext=(6, 6 - 12 * k), color=line.get_color(), fontsize=9)  # stacked labels

    ax.set_xlabel("Deflection (mm)")
    ax.set_ylabel("Force (N)")
    ax.set_title(args.title)
    ax.grid(True, alpha=0.3)
    ax.margins(x=0.03, y=0.1)  # room for the maximum labels
    ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out)
    print("plot_curves: wrote %s" % args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
