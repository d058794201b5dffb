#!/usr/bin/env python3
"""culm deck of the bonded cantilever tube (workloads tube12x11 / tube12x100).

The tube is L rings of M equal spheres (radius R = 0.77 mm). Ring k lies in the plane
x = k h; sphere i of ring k sits at angle th = 2 pi i / M, plus half a pitch (pi / M) on
odd rings, at (k h, rr cos th, rr sin th). The ring radius rr = d / (2 sin(pi / M)) makes
neighbours within a ring touch; the ring pitch h = sqrt(d^2 - (2 rr sin(pi / (2 M)))^2)
makes each sphere touch the two nearest spheres of each neighbouring ring. Every sphere is
thus bonded to 2 in-ring and 4 neighbouring-ring spheres (a triangulated shell):
M L + 2 M (L - 1) bonds (132 spheres / 372 bonds for 12 x 11, 1200 / 3576 for 12 x 100).
The next-nearest pair is 1.71 d apart (M = 12), so creating bonds between pairs with a
gap below 5 % of r_i + r_j (contact_radius_factor = 1.05) gives exactly this topology.

Spheres are numbered ring by ring (ring 0 first, ids from 1), as in the Yade deck of
bench/peers. Ring 0 is clamped (a [[groups]] entry with fixed = true); the last ring
carries a constant transverse load of --tip-force newton in total (-z), shared equally
(a [[groups]] entry with external_force), unless --no-tip-force; gravity acts on all
spheres.

The physics (materials, bonds, time step) comes from the base deck (default
bench/decks/tube.toml next to this script); this script writes the spheres to a LAMMPS
data file beside the deck (FILE with .data for .toml), appends the [[data_files]] and
[[groups]] entries to the base deck and writes the result.

usage: gen_tube.py M L [-o FILE] [--base DECK] [--tip-force F] [--no-tip-force]
                   [--steps N]
  --steps N  set [simulation] duration to N x dt of the base deck
"""
import argparse
import math
import os
import re
import sys

RADIUS = 0.77e-3
DIAMETER = 2.0 * RADIUS


def tube_positions(m, rings):
    rr = DIAMETER / (2.0 * math.sin(math.pi / m))
    h = math.sqrt(DIAMETER ** 2 - (2.0 * rr * math.sin(math.pi / (2.0 * m))) ** 2)
    pos = []
    for k in range(rings):
        for i in range(m):
            th = 2.0 * math.pi * i / m + (k % 2) * math.pi / m
            pos.append((k * h, rr * math.cos(th), rr * math.sin(th)))
    return pos


def expected_bonds(m, rings):
    return m * rings + 2 * m * (rings - 1)


def pairs_within(pos, factor):
    """Number of pairs whose surface gap is at most (factor - 1) d (brute force)."""
    lim = factor * DIAMETER
    n = 0
    for a in range(len(pos)):
        xa = pos[a]
        for b in range(a + 1, len(pos)):
            if math.dist(xa, pos[b]) <= lim:
                n += 1
    return n


def fmt(v):
    return "[" + ", ".join(format(c, ".17g") for c in v) + "]"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("m", type=int, help="spheres per ring")
    ap.add_argument("rings", type=int, help="number of rings")
    ap.add_argument("-o", "--output")
    ap.add_argument("--base", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "decks", "tube.toml"))
    ap.add_argument("--tip-force", type=float, default=2e-3, help="total tip load in N (default 2e-3)")
    ap.add_argument("--no-tip-force", action="store_true")
    ap.add_argument("--steps", type=int)
    args = ap.parse_args()
    if args.m < 3 or args.rings < 2:
        ap.error("need at least 3 spheres per ring and 2 rings")
    out = args.output or f"tube{args.m}x{args.rings}.toml"
    base = open(args.base).read()
    if args.steps is not None:
        dt = re.search(r"^dt\s*=\s*([0-9.eE+-]+)", base, re.M)
        if not dt:
            sys.exit(f"{args.base}: no 'dt = ...' line to derive the duration from")
        base, n = re.subn(r"^duration\s*=\s*[0-9.eE+-]+.*$",
                          f"duration = {args.steps * float(dt.group(1)):.17g}   # {args.steps} steps",
                          base, count=1, flags=re.M)
        if n != 1:
            sys.exit(f"{args.base}: no 'duration = ...' line")
    m = re.search(r"^contact_radius_factor\s*=\s*([0-9.eE+-]+)", base, re.M)
    factor = float(m.group(1)) if m else 1.1
    pos = tube_positions(args.m, args.rings)
    nb = pairs_within(pos, factor)
    want = expected_bonds(args.m, args.rings)
    if nb != want:
        sys.exit(f"contact_radius_factor {factor} bonds {nb} pairs, not the triangulated shell's {want}")
    # the spheres go to a LAMMPS data file beside the deck (id type diameter density x y z,
    # ids from 1, ring by ring): culm reads 1200 lines there in about a millisecond, while
    # parsing as many [[particles]] tables takes tens (the tube's start-up)
    data = os.path.splitext(out)[0] + ".data"
    rho = re.search(r"^density\s*=\s*([0-9.eE+-]+)", base, re.M)
    if not rho:
        sys.exit(f"{args.base}: no 'density = ...' line for the data file")
    lo = [min(p[c] for p in pos) - DIAMETER for c in range(3)]
    hi = [max(p[c] for p in pos) + DIAMETER for c in range(3)]
    dl = [f"# culm tube {args.m} x {args.rings} (bench/gen_tube.py): {len(pos)} spheres", "",
          f"{len(pos)} atoms", "1 atom types", ""]
    dl += [f"{format(lo[c], '.17g')} {format(hi[c], '.17g')} {a}lo {a}hi" for c, a in enumerate("xyz")]
    dl += ["", "Atoms # sphere", ""]
    dl += [f"{k + 1} 1 {format(DIAMETER, '.17g')} {rho.group(1)} " + " ".join(format(c, ".17g") for c in p)
           for k, p in enumerate(pos)]
    with open(data, "w") as f:
        f.write("\n".join(dl) + "\n")
    mat = re.search(r"^\[materials\.([A-Za-z0-9_-]+)\]", base, re.M)
    if not mat:
        sys.exit(f"{args.base}: no [materials.NAME] table")
    n0, n1 = (args.rings - 1) * args.m + 1, args.rings * args.m
    fz = -args.tip_force / args.m
    lines = [base.rstrip("\n"), "",
             f"# ---- generated by gen_tube.py {args.m} {args.rings}: {len(pos)} spheres, "
             f"{want} bonds expected; ring 0 clamped"
             + ("" if args.no_tip_force else f", {args.tip_force:g} N on the last ring") + " ----",
             "", "[[data_files]]", f'path = "{os.path.basename(data)}"', f'material = "{mat.group(1)}"',
             'format = "lammps"',
             "", "[[groups]]   # ring 0", f"ids = [1, {args.m}]", "fixed = true"]
    if not args.no_tip_force:
        lines += ["", "[[groups]]   # the last ring, each sphere 1/M of the tip load", f"ids = [{n0}, {n1}]",
                  f"external_force = {fmt((0.0, 0.0, fz))}"]
    with open(out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"{out} (+ {os.path.basename(data)}): {len(pos)} spheres, {want} bonds by contact (factor {factor})")


if __name__ == "__main__":
    main()
