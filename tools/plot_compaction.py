#!/usr/bin/python3
"""Plots a compaction run (culm compact, docs/bales.md) from its compaction.csv.

    /usr/bin/python3 tools/plot_compaction.py RUN_DIR [OUT.png] [--json]

RUN_DIR holds compaction.csv (and profile.csv). The PNG has four panels: the pressure on the
plunger and on each chamber wall against the bulk density, with the power law
P = a rho^b fitted to the plunger's pressure after first contact (log-log least squares);
the relaxation of the hold with the fitted Maxwell curve P_inf + (P0 - P_inf) exp(-t/tau);
the density profile along the compaction axis; the kinetic energy and the broken bonds over
time. The fitted numbers are printed (--json: as one JSON line). Default OUT: RUN_DIR/compaction.png.
"""
import csv
import json
import math
import os
import sys

import numpy as np


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    return {h: np.array([float(r[k]) for r in body]) for k, h in enumerate(head)}


def power_law(rho, p):
    """a, b of P = a rho^b over the points with P > 0 (log-log least squares)."""
    m = (p > 0) & (rho > 0)
    if m.sum() < 2:
        return float("nan"), float("nan")
    b, loga = np.polyfit(np.log(rho[m]), np.log(p[m]), 1)
    return float(math.exp(loga)), float(b)


def maxwell(t, p):
    """tau, P_inf, P0 of P_inf + (P0 - P_inf) exp(-(t - t0)/tau): tau by a scan of log tau,
    the two amplitudes linear for each; tau = 0 where the curve does not decay."""
    if len(t) < 3 or t[-1] <= t[0]:
        return 0.0, float("nan"), float("nan")
    s = t - t[0]
    span = s[-1]
    best = None
    for tau in np.exp(np.linspace(math.log(span * 1e-3), math.log(span * 1e1), 2000)):
        e = np.exp(-s / tau)
        A = np.vstack([np.ones_like(e), e]).T
        c, *_ = np.linalg.lstsq(A, p, rcond=None)
        if c[0] < 0:   # a pressure does not relax below zero: P_inf = 0
            c = np.array([0.0, float(e @ p) / float(e @ e)])
        r = float(np.sum((A @ c - p) ** 2))
        if best is None or r < best[0]:
            best = (r, tau, c)
    _, tau, c = best
    if c[1] <= 0:
        return 0.0, float("nan"), float("nan")
    return float(tau), float(c[0]), float(c[0] + c[1])


def main(argv):
    args = [a for a in argv[1:] if not a.startswith("--")]
    as_json = "--json" in argv
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    run = args[0]
    out = args[1] if len(args) > 1 else os.path.join(run, "compaction.png")
    path = os.path.join(run, "compaction.csv")
    if not os.path.exists(path):
        print(f"plot_compaction: no {path}", file=sys.stderr)
        return 2
    d = read_csv(path)
    phase, rho, p = d["phase"], d["density_kg_m3"], d["plunger_pressure_Pa"]
    walls = [h[: -len("_pressure_Pa")] for h in d if h.endswith("_pressure_Pa") and h != "plunger_pressure_Pa"]
    comp = phase == 1
    contact = comp & (p > 0.01 * max(1e-300, p[comp].max() if comp.any() else 0))
    a, b = power_law(rho[contact], p[contact])
    hold = phase == 2
    tau, p_inf, p0 = maxwell(d["time_s"][hold], p[hold])
    pmax = float(p[(phase == 1) | hold].max()) if ((phase == 1) | hold).any() else float("nan")
    ratio = float(p[hold][-1] / pmax) if hold.any() and pmax > 0 else float("nan")
    fit = {"power_law_a": a, "power_law_b": b, "maxwell_time_s": tau, "relaxed_pressure_Pa": p_inf,
           "peak_pressure_Pa": pmax, "relaxation_ratio": ratio}

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    g = ax[0][0]
    g.plot(rho[comp], p[comp] / 1e3, label="plunger")
    for w in walls:
        q = d[w + "_pressure_Pa"]
        if np.isfinite(q[comp]).any():
            g.plot(rho[comp], q[comp] / 1e3, label=w, lw=0.8)
    if math.isfinite(b):
        rr = np.linspace(rho[contact].min(), rho[contact].max(), 100)
        g.plot(rr, a * rr ** b / 1e3, "k--", label=f"P = {a:.3g} rho^{b:.3g}")
    g.set_xlabel("bulk density (kg/m3)")
    g.set_ylabel("pressure (kPa)")
    g.set_title("compression")
    g.legend(fontsize=7)
    g = ax[0][1]
    if hold.any():
        th = d["time_s"][hold]
        g.plot((th - th[0]) * 1e3, p[hold] / 1e3, label="plunger")
        if tau > 0:
            s = th - th[0]
            g.plot(s * 1e3, (p_inf + (p0 - p_inf) * np.exp(-s / tau)) / 1e3, "k--", label=f"Maxwell tau = {tau:.3g} s")
        g.legend(fontsize=7)
    g.set_xlabel("time in the hold (ms)")
    g.set_ylabel("pressure (kPa)")
    g.set_title(f"relaxation (P_end / P_max = {ratio:.3f})")
    g = ax[1][0]
    prof = os.path.join(run, "profile.csv")
    if os.path.exists(prof):
        pr = read_csv(prof)
        g.plot(pr["density_peak_kg_m3"], pr["z_m"] * 1e3, label="at the target")
        g.plot(pr["density_end_kg_m3"], pr["z_m"] * 1e3, label="at the end")
        g.legend(fontsize=7)
    g.set_xlabel("density (kg/m3)")
    g.set_ylabel("height above the floor (mm)")
    g.set_title("density profile")
    g = ax[1][1]
    g.plot(d["time_s"], d["kinetic_energy_J"], label="kinetic energy (J)")
    g.set_xlabel("time (s)")
    g.set_ylabel("kinetic energy (J)")
    g2 = g.twinx()
    for h in d:
        if h.startswith("broken_"):
            g2.plot(d["time_s"], d[h], "--", label=h)
    g2.set_ylabel("bonds broken")
    g.set_title("energy and bonds")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    if as_json:
        print(json.dumps(fit))
    else:
        for k, v in fit.items():
            print(f"{k}: {v:.6g}")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
