#!/usr/bin/env python3
"""Initial state of the settle-dense / settle-fall workloads as a LAMMPS data file.

Every code (culm, LIGGGHTS, LAMMPS, Yade) reads the file this script writes, so all of
them start from the same state.

Geometry: NX x NY x NZ equal spheres (radius R = 0.77 mm, density 528 kg/m3) on a simple
cubic lattice of pitch a = f * d (d = 2 R). Sphere (m, j, k) sits at
((m + 1/2) a, (j + 1/2) a, (k + 1/2) a); the box is [0, NX a] x [0, NY a] x [0, NZ a + 2 d].
Spheres are numbered with m fastest, then j, then k. Each sphere, in that order, draws
three numbers u, v, w uniform in [-v0, v0] from Python's random.Random(12345) and gets
the velocity (u, v, vz + w).

  preset   f     v0 (m/s)   vz (m/s)
  dense    1.0   0.1        0        touching lattice: a dense bed jostling under gravity
  fall     1.2   0.3        -1.0     an open lattice falling onto the floor

The default size is 25 x 25 x 32 = 20000 spheres. Numbers are written with 12
significant digits (10 for the diameter and density).

Format: atom_style sphere (LAMMPS) / granular (LIGGGHTS):
  Atoms:       id type diameter density x y z
  Velocities:  id vx vy vz wx wy wz

usage: gen_lattice.py PRESET [NX NY NZ] [-o FILE] [--info]
  -o FILE  output path (default settle_PRESET.data in the current folder)
  --info   also print the box edges as "lx ly lz" on the last line (for the drivers)
"""
import argparse
import random

RADIUS = 0.77e-3
DIAMETER = 2.0 * RADIUS
DENSITY = 528.0
SEED = 12345

# preset -> (pitch in diameters, velocity amplitude v0, mean vertical velocity vz)
PRESETS = {
    "dense": (1.0, 0.1, 0.0),
    "fall": (1.2, 0.3, -1.0),
}


def g12(x):
    return format(x, ".12g")


def lattice(preset, nx, ny, nz):
    """Return (atoms, velocities, box) for the preset; atoms are (id, x, y, z)."""
    pitch, v0, vz = PRESETS[preset]
    a = pitch * DIAMETER
    draw = random.Random(SEED)
    atoms, vels = [], []
    n = 0
    for k in range(nz):
        for j in range(ny):
            for m in range(nx):
                n += 1
                atoms.append((n, (m + 0.5) * a, (j + 0.5) * a, (k + 0.5) * a))
                u = draw.uniform(-v0, v0)
                v = draw.uniform(-v0, v0)
                w = draw.uniform(-v0, v0)
                vels.append((n, u, v, vz + w))
    box = (nx * a, ny * a, nz * a + 2.0 * DIAMETER)
    return atoms, vels, box


def write(path, preset, nx, ny, nz):
    pitch, v0, vz = PRESETS[preset]
    atoms, vels, box = lattice(preset, nx, ny, nz)
    lines = [
        f"culm bench lattice '{preset}' {nx}x{ny}x{nz}, pitch {pitch} d, v0 {v0}, vz {vz}, "
        f"random.Random({SEED})",
        "",
        f"{len(atoms)} atoms",
        "1 atom types",
        "",
        f"0 {g12(box[0])} xlo xhi",
        f"0 {g12(box[1])} ylo yhi",
        f"0 {g12(box[2])} zlo zhi",
        "",
        "Atoms",
        "",
    ]
    d, rho = format(DIAMETER, ".10g"), format(DENSITY, ".10g")
    lines += [f"{i} 1 {d} {rho} {g12(x)} {g12(y)} {g12(z)}" for i, x, y, z in atoms]
    lines += ["", "Velocities", ""]
    lines += [f"{i} {g12(u)} {g12(v)} {g12(w)} 0 0 0" for i, u, v, w in vels]
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return len(atoms), box


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("preset", choices=sorted(PRESETS))
    ap.add_argument("size", nargs="*", type=int, help="NX NY NZ (default 25 25 32)")
    ap.add_argument("-o", "--output")
    ap.add_argument("--info", action="store_true")
    args = ap.parse_args()
    if args.size and len(args.size) != 3:
        ap.error("give the lattice size as three integers NX NY NZ")
    nx, ny, nz = args.size or (25, 25, 32)
    if min(nx, ny, nz) < 1:
        ap.error("the lattice size must be positive")
    path = args.output or f"settle_{args.preset}.data"
    n, box = write(path, args.preset, nx, ny, nz)
    print(f"{path}: {n} spheres, box {box[0]:.6g} x {box[1]:.6g} x {box[2]:.6g} m")
    if args.info:
        print(" ".join(g12(b) for b in box))


if __name__ == "__main__":
    main()
