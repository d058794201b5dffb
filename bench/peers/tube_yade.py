# culm bench, tube12x11 / tube12x100 in Yade 2023.02a (Debian 12): a bonded cantilever tube.
#   yade -jT -n -x tube_yade.py M L NSTEPS              (T OpenMP threads)
# L rings of M spheres (r = 0.77 mm), odd rings turned half a pitch, every sphere bonded to
# its 2 in-ring and 4 neighbouring-ring neighbours (the same positions as bench/gen_tube.py).
# Bonds: CohFrictMat (E 4 GPa, nu 0.3 = k_s/k_n, cohesion 1e8 Pa, moments with
# alphaKr = alphaKtw = 2, elastic: etaRoll = etaTwist = -1), created on the first step
# between pairs within 1.05 x (r1 + r2). Ring 0 clamped (all 6 DOFs), 2 mN (-z) shared
# over the last ring, gravity on, NewtonIntegrator damping 0.2, dt = 1e-7 s.
# Prints one line "culm-bench yade ... loop_s=..." for the driver.
import math
import sys
import time

from yade import utils

m, rings, nsteps = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
r = 0.77e-3
d = 2.0 * r
tip_force = 2e-3

stalk = O.materials.append(CohFrictMat(
    young=4e9, poisson=0.3, density=528.0, frictionAngle=math.atan(0.4),
    isCohesive=True, normalCohesion=1e8, shearCohesion=1e8,
    momentRotationLaw=True, alphaKr=2.0, alphaKtw=2.0, etaRoll=-1.0, etaTwist=-1.0,
    fragile=True))

ring_r = d / (2.0 * math.sin(math.pi / m))
pitch = math.sqrt(d * d - (2.0 * ring_r * math.sin(math.pi / (2.0 * m))) ** 2)
centres = []
for k in range(rings):
    for i in range(m):
        th = 2.0 * math.pi * i / m + (k % 2) * math.pi / m
        centres.append((k * pitch, ring_r * math.cos(th), ring_r * math.sin(th)))
ids = O.bodies.append([utils.sphere(c, r, material=stalk) for c in centres])
for i in ids[:m]:
    O.bodies[i].state.blockedDOFs = "xyzXYZ"
tip = ids[-m:]

O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(aabbEnlargeFactor=1.05, label="aabb")], verletDist=0.1 * r),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom6D(interactionDetectionFactor=1.05, label="geom")],
        [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True)],
        [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=True, always_use_moment_law=True)],
    ),
    NewtonIntegrator(gravity=(0, 0, -9.81), damping=0.2),
]
O.dt = 1e-7
O.step()                       # set-up step: bonds every pair within the detection factor
aabb.aabbEnlargeFactor = -1.0  # plain contact detection from now on
geom.interactionDetectionFactor = -1.0


def intact():
    return sum(1 for i in O.interactions if i.isReal and not i.phys.cohesionBroken)


bonds0 = intact()
for i in tip:
    O.forces.setPermF(i, Vector3(0.0, 0.0, -tip_force / m))

start = time.time()
O.run(nsteps, True)
loop_s = time.time() - start
dz = sum(O.bodies[i].state.pos[2] - O.bodies[i].state.refPos[2] for i in tip) / m
print(f"culm-bench yade tube threads={O.numThreads} N={len(ids)} bonds={bonds0} bonds_end={intact()} "
      f"steps={nsteps} loop_s={loop_s:.4f} tip_dz={dz:.4e}")
