# culm bench, settle-dense / settle-fall in Yade 2023.02a (Debian 12).
#   yade -jT -n -x settle_yade.py DATAFILE NSTEPS        (T OpenMP threads)
# DATAFILE is the LAMMPS data file of bench/gen_lattice.py. Model: FrictMat spheres,
# Hertz-Mindlin (Ip2_FrictMat_FrictMat_MindlinPhys with en = es = 0.4), friction 0.4,
# five Wall bodies (floor and four sides of the data box, same material), no damping.
# Prints one line "culm-bench yade ... loop_s=..." for the driver.
import math
import sys
import time

from yade import utils

data_file, nsteps = sys.argv[1], int(sys.argv[2])
skin = 1.54e-4

lo, hi = {}, {}
spheres, velocity = {}, {}
section = None
with open(data_file) as f:
    for raw in f:
        tok = raw.split()
        if not tok:
            continue
        if len(tok) == 4 and tok[2].endswith("lo") and tok[3].endswith("hi"):
            lo[tok[2][0]], hi[tok[2][0]] = float(tok[0]), float(tok[1])
            continue
        if tok[0] in ("Atoms", "Velocities"):
            section = tok[0]
            continue
        if section == "Atoms" and len(tok) >= 7:
            spheres[int(tok[0])] = (0.5 * float(tok[2]), float(tok[3]), tuple(map(float, tok[4:7])))
        elif section == "Velocities" and len(tok) >= 4:
            velocity[int(tok[0])] = tuple(map(float, tok[1:4]))

density = next(iter(spheres.values()))[1]
grain = O.materials.append(FrictMat(young=4e9, poisson=0.3, density=density,
                                    frictionAngle=math.atan(0.4)))
new_bodies = []
for key in sorted(spheres):
    radius, _, centre = spheres[key]
    body = utils.sphere(centre, radius, material=grain)
    body.state.vel = Vector3(*velocity.get(key, (0.0, 0.0, 0.0)))
    new_bodies.append(body)
O.bodies.append(new_bodies)
O.bodies.append([
    utils.wall(lo["z"], axis=2, sense=1, material=grain),
    utils.wall(lo["x"], axis=0, sense=1, material=grain),
    utils.wall(hi["x"], axis=0, sense=-1, material=grain),
    utils.wall(lo["y"], axis=1, sense=1, material=grain),
    utils.wall(hi["y"], axis=1, sense=-1, material=grain),
])

O.engines = [
    ForceResetter(),
    # verletDist is the sweep distance: rebuild after a move of skin / 2, like the MD codes
    InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Wall_Aabb()], verletDist=0.5 * skin),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom(), Ig2_Wall_Sphere_ScGeom()],
        [Ip2_FrictMat_FrictMat_MindlinPhys(en=0.4, es=0.4)],
        [Law2_ScGeom_MindlinPhys_Mindlin()],
    ),
    NewtonIntegrator(gravity=(0, 0, -9.81), damping=0.0),
]
O.dt = 1e-6

O.run(1, True)                 # set-up step: first collision detection (not timed)
start = time.time()
O.run(nsteps, True)
loop_s = time.time() - start

n = len(spheres)
pairs = 0
for i in O.interactions:
    if i.isReal and isinstance(O.bodies[i.id1].shape, Sphere) and isinstance(O.bodies[i.id2].shape, Sphere):
        pairs += 1
ke = sum(0.5 * b.state.mass * b.state.vel.squaredNorm() for b in O.bodies if isinstance(b.shape, Sphere))
print(f"culm-bench yade settle threads={O.numThreads} N={n} steps={nsteps} loop_s={loop_s:.4f} "
      f"contacts_per_particle={2.0 * pairs / n:.3f} KE={ke:.4g}")
