#!/usr/bin/python3
"""Plots of a `culm calibrate` output folder.

    /usr/bin/python3 tools/plot_calibration.py DIR

Reads DIR/effects.csv and DIR/ascent.csv and writes, for every stage S in them:
  DIR/pareto-S.png  Pareto chart of |t| per factor (dummies hatched), the critical t as a line
  DIR/ascent-S.png  steepest-ascent path: mean F_B per row against the row number, each run
                    as a dot, the target as a line, the chosen row marked
  DIR/curves-S.png  the measured mean curve (DIR/measured.csv, with its +-1 sd band) and the
                    mean curve of the chosen point's runs (DIR/curve-S.csv) on one plot
`culm calibrate` runs this itself; run it by hand to redraw the plots.
"""
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_csv(path):
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def number(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def stages_of(rows):
    order = []
    for r in rows:
        if r["stage"] not in order:
            order.append(r["stage"])
    return order


def pareto(rows, stage, out):
    rows = [r for r in rows if r["stage"] == stage]
    if not rows:
        return None
    rows.sort(key=lambda r: -number(r["abs_t"]))
    t_crit = number(rows[0]["t_crit"])
    names = [r["symbol"] for r in rows]
    values = [number(r["abs_t"]) for r in rows]
    fig, ax = plt.subplots(figsize=(7.0, 0.35 * len(rows) + 1.6))
    y = list(range(len(rows)))[::-1]
    for yi, r, v in zip(y, rows, values):
        dummy = r["kind"] == "dummy"
        significant = r["significant"] == "1"
        color = "0.75" if dummy else ("tab:red" if significant else "tab:blue")
        ax.barh(yi, v, color=color, hatch="//" if dummy else None, edgecolor="0.3", linewidth=0.5)
    ax.set_yticks(y)
    ax.set_yticklabels([n + (" (dummy)" if r["kind"] == "dummy" else "") for n, r in zip(names, rows)])
    ax.axvline(t_crit, color="k", linestyle="--", linewidth=1.0,
               label="critical t = %.3g (df = %s)" % (t_crit, rows[0]["df"]))
    ax.set_xlabel("|t| = |effect| / S")
    ax.set_title("Effects on F_B, stage %s" % stage)
    ax.legend(loc="lower right")
    fig.tight_layout()
    path = os.path.join(out, "pareto-%s.png" % stage)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def ascent(rows, stage, out):
    rows = [r for r in rows if r["stage"] == stage]
    if not rows:
        return None
    target = number(rows[0]["target_N"])
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    for phase, marker, color in (("coarse", "o", "tab:blue"), ("fine", "s", "tab:green")):
        sel = [r for r in rows if r["phase"] == phase]
        if not sel:
            continue
        ax.plot([int(r["row"]) for r in sel], [number(r["mean_N"]) for r in sel], marker=marker, color=color,
                linestyle="-", label="%s (mean)" % phase)
        for r in sel:
            runs = [number(v) for v in r["runs_N"].split(";") if v]
            ax.plot([int(r["row"])] * len(runs), runs, ".", color=color, alpha=0.5)
    chosen = [r for r in rows if r["chosen"] == "1"]
    for r in chosen:
        ax.plot(int(r["row"]), number(r["mean_N"]), "*", markersize=16, color="tab:red",
                label="chosen: no. %s, %.2f N" % (r["row"], number(r["mean_N"])))
    ax.axhline(target, color="k", linestyle="--", linewidth=1.0, label="target %.2f N" % target)
    ax.set_xlabel("row (no.)")
    ax.set_ylabel("F_B (N)")
    ax.set_xticks(sorted({int(r["row"]) for r in rows}))
    ax.set_title("Steepest ascent, stage %s" % stage)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    path = os.path.join(out, "ascent-%s.png" % stage)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def curves(out, stage):
    sim = read_csv(os.path.join(out, "curve-%s.csv" % stage))
    if not sim:
        return None
    meas = read_csv(os.path.join(out, "measured.csv"))
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    if meas:
        x = [number(r["deflection_mm"]) for r in meas]
        y = [number(r["force_N"]) for r in meas]
        sd = [number(r["sd_N"]) for r in meas]
        ax.plot(x, y, color="k", linewidth=1.5, label="measured mean (%s curves)" % meas[0].get("curves", "?"))
        if all(math.isfinite(s) for s in sd):
            ax.fill_between(x, [a - s for a, s in zip(y, sd)], [a + s for a, s in zip(y, sd)], color="0.8",
                            label="measured +-1 sd")
    x = [number(r["deflection_mm"]) for r in sim]
    y = [number(r["force_N"]) for r in sim]
    ax.plot(x, y, color="tab:red", linewidth=1.5, label="simulated mean, chosen point (%s runs)" % sim[0].get("curves", "?"))
    ax.set_xlabel("deflection (mm)")
    ax.set_ylabel("force (N)")
    ax.set_title("%s, stage %s" % ("Measured and simulated mean curves" if meas else "Simulated mean curve", stage))
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    path = os.path.join(out, "curves-%s.png" % stage)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv):
    if len(argv) != 2 or argv[1] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if len(argv) == 2 else 2
    out = argv[1]
    effects = read_csv(os.path.join(out, "effects.csv"))
    steps = read_csv(os.path.join(out, "ascent.csv"))
    if not effects and not steps:
        print("plot_calibration.py: %s has no effects.csv or ascent.csv rows" % out, file=sys.stderr)
        return 1
    for stage in stages_of(effects):
        print(pareto(effects, stage, out))
    for stage in stages_of(steps):
        print(ascent(steps, stage, out))
    for stage in stages_of(effects + steps):
        path = curves(out, stage)
        if path:
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
