#!/usr/bin/env python3
"""culm throughput benchmark: runs every workload in culm and in the peer codes and
prints one table (element-steps per second, ratio culm / peer, all from this run).

Normally started by bench/run.sh, which builds culm first. See bench/README.md.

usage: bench.py [--quick] [--skip-peers] [--culm PATH] [--repeats N]
                [--only W1,W2,...] [--threads 1,2] [--report FILE]
"""
import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import gen_lattice  # noqa: E402
import gen_tube  # noqa: E402

# ----------------------------------------------------------------------------------------
# Workload sizes and step counts. "full" is the benchmark, "quick" keeps it from rotting.
# Peers' step counts follow their measured figures (bench/README.md): Yade runs settle-dense
# for 500 steps only (its rate is stationary there), everything else runs the same steps.
FULL = {
    "settle-dense": dict(lattice=(25, 25, 32), steps=5000, yade_steps=500),
    "settle-fall": dict(lattice=(25, 25, 32), steps=15000, yade_steps=15000),
    # the settle-fall bed into an STL box (and, as its twin, into the box of planes)
    "settle-mesh": dict(lattice=(25, 25, 32), steps=15000, divisions=8),
    "tube12x11": dict(m=12, rings=11, steps=200000),
    "tube12x100": dict(m=12, rings=100, steps=25000, probe=True),
    "bend-internode": dict(set=["bending.settle_time=1e-3", "bending.stroke=1e-3"]),
    "capsules-2e4": dict(count=(10, 40, 50), steps=500),
    "capsules-2e5": dict(count=(20, 100, 100), steps=500),
    # culm doe bench/decks/doe16.toml (16 Plackett-Burman runs); the xargs fallback runs the
    # same bend settings as separate processes
    "bend-batch": dict(runs=16, set=["bending.settle_time=1e-3", "bending.stroke=2e-4"], probe=True),
    # the compaction of bonded stalk pieces in crossed layers (bench/decks/bale.toml): chains
    # of `chain` elements, `rows` of them across, `layers` layers of each orientation
    "bale-m": dict(chain=24, rows=92, layers=45, steps=500),
    "bale-l": dict(chain=49, rows=188, layers=54, steps=300),
}
QUICK = {
    "settle-dense": dict(lattice=(4, 4, 4), steps=50, yade_steps=50),
    "settle-fall": dict(lattice=(4, 4, 4), steps=50, yade_steps=50),
    "settle-mesh": dict(lattice=(4, 4, 4), steps=50, divisions=2),
    "tube12x11": dict(m=12, rings=3, steps=200),
    "tube12x100": dict(m=12, rings=5, steps=100, probe=True),
    "bend-internode": dict(set=["bending.settle_time=1e-4", "bending.stroke=1e-5", "bending.gap=1e-5"]),
    "capsules-2e4": dict(count=(4, 4, 4), steps=50),
    "capsules-2e5": dict(count=(8, 8, 8), steps=50),
    "bend-batch": dict(runs=4, set=["bending.settle_time=1e-4", "bending.stroke=1e-5", "bending.gap=1e-5"], probe=True,
                       doe_set=['design.kind="sylvester-hadamard"', "design.runs=4", "bending.settle_time=1e-4",
                                "bending.stroke=1e-5", "bending.gap=1e-5"]),
    "bale-m": dict(chain=4, rows=4, layers=2, steps=50),
    "bale-l": dict(chain=5, rows=5, layers=3, steps=50),
}
WORKLOADS = list(FULL)
PEERS_OF = {
    "settle-dense": ["liggghts", "lammps", "yade"],
    "settle-fall": ["liggghts", "lammps", "yade"],
    "settle-mesh": ["liggghts"],
    "tube12x11": ["yade"],
    "tube12x100": ["yade"],
}
PEER_BINARIES = {"liggghts": "liggghts", "lammps": "lmp", "yade": "yade"}
CAPSULE_LENGTH, CAPSULE_PITCH = 10.0e-3, 1.54e-3    # as in bench/decks/capsules-*.toml


class Ctx:
    def __init__(self, args):
        self.quick = args.quick
        self.sizes = QUICK if args.quick else FULL
        self.repeats = args.repeats or (1 if args.quick else 3)
        self.threads = [int(t) for t in args.threads.split(",")]
        # quick mode runs installed peers at the first count only: it checks the commands, and
        # Yade's start-up (seconds) would otherwise dominate the minute quick mode may take
        self.peer_threads = self.threads[:1] if args.quick else self.threads
        self.culm = args.culm
        self.ref_culm = os.path.abspath(args.ref_culm) if args.ref_culm else None
        self.results_dir = os.path.join(HERE, "results")
        self.work = os.path.join(self.results_dir, "work-quick" if args.quick else "work")
        self.logs = os.path.join(self.results_dir, "logs")
        self.gnu_time = "/usr/bin/time" if os.access("/usr/bin/time", os.X_OK) else None
        self.peers = []
        self.skip = {tuple(x.split(":", 1)) for x in args.skip.split(",") if ":" in x}
        self.notes = []
        self.failures = []          # culm workloads that failed (exit code)
        self.peer_failures = []
        # the CPU of every 1-thread (1-rank) run and of the batch's runs one after another:
        # a 1-thread run would otherwise land on either vCPU, and this machine's vCPUs differ
        # by up to a third in speed, which of them is slower changing within the hour
        allowed = sorted(os.sched_getaffinity(0))
        if args.pin_cpu == "none":
            self.pin = None
        elif args.pin_cpu == "first":
            self.pin = allowed[0]
        else:
            if not args.pin_cpu.isdigit() or int(args.pin_cpu) not in allowed:
                sys.exit(f"bench: --pin-cpu {args.pin_cpu}: expected none, first or one of the CPUs {allowed}")
            self.pin = int(args.pin_cpu)


# ----------------------------------------------------------------------------------------
def log(msg):
    print(msg, flush=True)


def pinned_to(cpu):
    """A preexec_fn that pins the child to cpu, or None for cpu None."""
    return None if cpu is None else (lambda: os.sched_setaffinity(0, {cpu}))


def log_header(cmd, cpu=None):
    """The first lines of a run's log: the CPU it was pinned to, if any, and its command."""
    return ("" if cpu is None else f"# taskset -c {cpu}\n") + "# " + " ".join(cmd) + "\n"


def timed(cmd, logfile, env=None, cwd=None, cpu=None):
    """Run cmd with stdin closed, pinned to cpu unless it is None; returns (rc, wall seconds
    from outside, max RSS kB or None)."""
    full = list(cmd)
    rss_file = None
    if CTX.gnu_time:
        fd, rss_file = tempfile.mkstemp(prefix="culm-bench-rss-")
        os.close(fd)
        full = [CTX.gnu_time, "-f", "%M", "-o", rss_file] + full
    e = dict(os.environ)
    e.update(env or {})
    with open(logfile, "w") as out:
        out.write(log_header(cmd, cpu))
        out.flush()
        t0 = time.perf_counter()
        rc = subprocess.call(full, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, env=e, cwd=cwd,
                             preexec_fn=pinned_to(cpu))
        wall = time.perf_counter() - t0
    rss = None
    if rss_file:
        try:
            with open(rss_file) as f:
                vals = [int(x) for x in f.read().split() if x.isdigit()]
            rss = vals[-1] if vals else None
        except OSError:
            pass
        os.unlink(rss_file)
    return rc, wall, rss


def last_json(logfile):
    with open(logfile) as f:
        for line in reversed(f.read().splitlines()):
            line = line.strip()
            if line.startswith("{") and line.endswith("}"):
                try:
                    return json.loads(line)
                except ValueError:
                    return None
    return None


def render(src, dst, values):
    """Copy deck src to dst replacing the value of every line tagged '# @tag' (each tag once)."""
    text = open(src).read()
    for tag, value in values.items():
        pat = re.compile(r"^(\s*[A-Za-z_]+\s*=\s*)(.*?)(\s*#\s*@" + re.escape(tag) + r"\b.*)$", re.M)
        text, n = pat.subn(lambda m: m.group(1) + value + m.group(3), text)
        if n != 1:
            raise RuntimeError(f"{src}: expected one line tagged '# @{tag}', found {n}")
    with open(dst, "w") as f:
        f.write(text)


def toml_vec(v):
    return "[" + ", ".join(repr(float(x)) if isinstance(x, float) else str(x) for x in v) + "]"


class Series:
    """Repeated timings of one configuration."""

    def __init__(self, workload, code, np_, elements, steps, bonds=None):
        self.workload, self.code, self.np = workload, code, np_
        self.elements, self.steps, self.bonds = elements, steps, bonds
        self.walls, self.loop_rates, self.rss, self.bytes = [], [], [], []
        self.phases = []            # culm: per-phase wall times of each run (--json phases)
        self.rc = 0
        self.log = ""
        self.extra = {}

    def ok(self):
        return self.rc == 0 and bool(self.walls)

    def wall(self):
        return statistics.median(self.walls)

    def rate(self):
        return self.elements * self.steps / self.wall()

    def loop_rate(self):
        return statistics.median(self.loop_rates) if self.loop_rates else None


RESULTS = []


PENDING = []


def run_series(s, make_cmd, parse_loop, env=None, cwd=None, is_culm=True, parse_for=None):
    """Queue a configuration's repeats; make_cmd(rep) -> argv, parse_loop(logfile) -> (rate, extra).
    They run at the next flush_series(), interleaved with the workload's other series (so
    make_cmd runs later: bind what it needs as default arguments, not by closure). With
    --ref-culm, a culm series (parse_for: its parse_loop's factory) gets a twin, code
    culm-ref, the same commands with the reference binary, interleaved with it."""
    PENDING.append((s, make_cmd, parse_loop, env, cwd, is_culm))
    if is_culm and CTX.ref_culm and parse_for is not None:
        t = Series(s.workload, "culm-ref", s.np, s.elements, s.steps, s.bonds)

        def ref_cmd(rep, make_cmd=make_cmd):
            return [CTX.ref_culm if a == CTX.culm else a for a in make_cmd(rep)]
        PENDING.append((t, ref_cmd, parse_for(t), env, cwd, True))
    return s


def flush_series():
    """Run the queued series' repeats round robin: repeat 0 of every code and thread count,
    then repeat 1, ... A slow spell of the machine (this VM's speed drifts by 10-50 % over
    an hour) then falls on culm and its peers alike instead of on one code's three runs, and
    the medians' ratios compare runs made minutes apart."""
    jobs = PENDING[:]
    PENDING.clear()
    for rep in range(CTX.repeats):
        for s, make_cmd, parse_loop, env, cwd, is_culm in jobs:
            if s.rc != 0:
                continue
            logfile = os.path.join(CTX.logs, f"{s.workload}_{s.code}_np{s.np}_r{rep}.log")
            rc, wall, rss = timed(make_cmd(rep), logfile, env=env, cwd=cwd, cpu=CTX.pin if s.np == 1 else None)
            s.log = os.path.relpath(logfile, ROOT)
            if rc != 0:
                s.rc = rc
                continue
            s.walls.append(wall)
            if rss:
                s.rss.append(rss)
            rate, extra = parse_loop(logfile)
            if rate:
                s.loop_rates.append(rate)
            s.extra.update(extra or {})
    for s, _, _, _, _, is_culm in jobs:
        RESULTS.append(s)
        status = "ok" if s.ok() else f"FAILED rc={s.rc} (log {s.log})"
        if s.ok():
            loop = s.loop_rate()
            log(f"  {s.workload:15s} {s.code:8s} np={s.np}  wall {s.wall():8.3f} s  "
                f"{s.rate():.3e} element-steps/s" + (f"  (loop {loop:.3e})" if loop else ""))
        else:
            log(f"  {s.workload:15s} {s.code:8s} np={s.np}  {status}")
            (CTX.failures if is_culm else CTX.peer_failures).append(f"{s.workload} {s.code} np={s.np}: {status}")


# ---------------------------------------------------------------------------- culm -------
def culm_json_loop(s):
    def parse(logfile):
        j = last_json(logfile)
        if not j:
            return None, {}
        if "bytes" in j:
            s.bytes.append(j["bytes"])
        if isinstance(j.get("phases"), dict):
            s.phases.append(j["phases"])
        extra = {k: j[k] for k in ("steps", "elements", "bonds", "kinetic_energy_J") if k in j}
        if "steps" in j:
            s.steps = int(j["steps"])
        if "elements" in j:
            s.elements = int(j["elements"])
        return j.get("element_steps_per_s"), extra
    return parse


def culm_run(workload, deck, elements, steps, dt, bonds=None, sets=()):
    for nt in CTX.threads:
        s = Series(workload, "culm", nt, elements, steps, bonds)
        cmd = [CTX.culm, "run", deck, "--json", "--quiet", "--threads", str(nt),
               "--set", f"simulation.duration={steps * dt!r}"]
        for kv in sets:
            cmd += ["--set", kv]
        run_series(s, lambda rep, cmd=cmd: cmd, culm_json_loop(s), parse_for=culm_json_loop)


# ---------------------------------------------------------------------------- peers ------
def mpi_prefix(np_):
    if np_ <= 1:
        return []
    return ["mpirun", "--allow-run-as-root", "-np", str(np_)]


def md_loop(elements, steps):
    def parse(logfile):
        text = open(logfile).read()
        m = re.findall(r"Loop time of ([0-9.eE+-]+) on", text)
        return (elements * steps / float(m[-1]) if m and float(m[-1]) > 0 else None), {}
    return parse


def yade_loop(elements, steps):
    def parse(logfile):
        text = open(logfile).read()
        m = re.findall(r"^culm-bench yade .*$", text, re.M)
        if not m:
            return None, {}
        kv = dict(t.split("=", 1) for t in m[-1].split() if "=" in t)
        loop = float(kv.get("loop_s", 0))
        kv.pop("loop_s", None)
        return (elements * steps / loop if loop > 0 else None), kv
    return parse


def peer_settle(workload, code, data, n, steps):
    peers = os.path.join(HERE, "peers")
    env = {"OMP_NUM_THREADS": "1"}
    for np_ in CTX.peer_threads:
        s = Series(workload, code, np_, n, steps)
        if code == "lammps":
            cmd = mpi_prefix(np_) + ["lmp", "-in", os.path.join(peers, "in.settle.lmp"), "-log", "none",
                                     "-var", "data", data, "-var", "nsteps", str(steps)]
            parse = md_loop(n, steps)
        elif code == "liggghts":
            cmd = mpi_prefix(np_) + ["liggghts", "-in", os.path.join(peers, "in.settle.liggghts"), "-log", "none",
                                     "-nocite", "-var", "data", data, "-var", "nsteps", str(steps)]
            parse = md_loop(n, steps)
        else:
            cmd = ["yade", f"-j{np_}", "-n", "-x", os.path.join(peers, "settle_yade.py"), data, str(steps)]
            parse = yade_loop(n, steps)
        run_series(s, lambda rep, cmd=cmd: cmd, parse, env=env, cwd=CTX.work, is_culm=False)


def peer_tube(workload, m, rings, steps, n, bonds):
    script = os.path.join(HERE, "peers", "tube_yade.py")
    for nt in CTX.peer_threads:
        s = Series(workload, "yade", nt, n, steps, bonds)
        cmd = ["yade", f"-j{nt}", "-n", "-x", script, str(m), str(rings), str(steps)]
        run_series(s, lambda rep, cmd=cmd: cmd, yade_loop(n, steps), env={"OMP_NUM_THREADS": "1"}, cwd=CTX.work,
                   is_culm=False)


# ---------------------------------------------------------------------------- workloads --
def w_settle(name):
    preset = name.split("-")[1]
    cfg = CTX.sizes[name]
    nx, ny, nz = cfg["lattice"]
    data = os.path.join(CTX.work, f"settle_{preset}.data")
    n, box = gen_lattice.write(data, preset, nx, ny, nz)
    deck = os.path.join(CTX.work, f"settle-{preset}.toml")
    render(os.path.join(HERE, "decks", f"settle-{preset}.toml"), deck,
           {"data": f'"settle_{preset}.data"',
            "x_hi": toml_vec([gen_lattice.g12(box[0]), 0.0, 0.0]),
            "y_hi": toml_vec([0.0, gen_lattice.g12(box[1]), 0.0])})
    log(f"{name}: {n} spheres ({nx}x{ny}x{nz}), {cfg['steps']} steps")
    culm_run(name, deck, n, cfg["steps"], 1e-6)
    for code in PEERS_OF[name]:
        if (code, name) in CTX.skip:
            CTX.notes.append(f"{code} {name}: left out of this run (--skip)")
        elif code in CTX.peers:
            peer_settle(name, code, data, n, cfg["yade_steps"] if code == "yade" else cfg["steps"])


def w_settle_mesh(name):
    """The settle-fall bed falling into an open box that is an STL mesh (culm's [[meshes]],
    LIGGGHTS' fix mesh/surface on the same file), and into the box of planes of the same
    shape (settle-mesh-planes: the mesh's cost over the planes)."""
    cfg = CTX.sizes[name]
    nx, ny, nz = cfg["lattice"]
    data = os.path.join(CTX.work, "settle_mesh.data")
    n, box = gen_lattice.write(data, "fall", nx, ny, nz)
    stl = os.path.join(CTX.work, "settle_mesh_box.stl")
    subprocess.run([sys.executable, os.path.join(ROOT, "tools", "make_mesh.py"), "box", "--size",
                    str(gen_lattice.g12(box[0])), str(gen_lattice.g12(box[1])), str(gen_lattice.g12(box[2])),
                    "--divisions", str(cfg["divisions"]), "--open-top", "-o", stl], check=True,
                   stdout=subprocess.DEVNULL)
    deck = os.path.join(CTX.work, "settle-mesh.toml")
    render(os.path.join(HERE, "decks", "settle-mesh.toml"), deck,
           {"data": '"settle_mesh.data"', "stl": '"settle_mesh_box.stl"'})
    planes = os.path.join(CTX.work, "settle-mesh-planes.toml")
    render(os.path.join(HERE, "decks", "settle-fall.toml"), planes,
           {"data": '"settle_mesh.data"',
            "x_hi": toml_vec([gen_lattice.g12(box[0]), 0.0, 0.0]),
            "y_hi": toml_vec([0.0, gen_lattice.g12(box[1]), 0.0])})
    log(f"{name}: {n} spheres ({nx}x{ny}x{nz}) into an STL box of {10 * cfg['divisions'] ** 2} triangles and into "
        f"its box of planes, {cfg['steps']} steps")
    culm_run(name, deck, n, cfg["steps"], 1e-6)
    culm_run(name + "-planes", planes, n, cfg["steps"], 1e-6)
    for code in PEERS_OF[name]:
        if (code, name) in CTX.skip:
            CTX.notes.append(f"{code} {name}: left out of this run (--skip)")
        elif code in CTX.peers:
            env = {"OMP_NUM_THREADS": "1"}
            for np_ in CTX.peer_threads:
                s = Series(name, code, np_, n, cfg["steps"])
                cmd = mpi_prefix(np_) + ["liggghts", "-in", os.path.join(HERE, "peers", "in.settle-mesh.liggghts"),
                                         "-log", "none", "-nocite", "-var", "data", data, "-var", "stl", stl,
                                         "-var", "nsteps", str(cfg["steps"])]
                run_series(s, lambda rep, cmd=cmd: cmd, md_loop(n, cfg["steps"]), env=env, cwd=CTX.work,
                           is_culm=False)


EXTERNAL_FORCE = None


def culm_has_external_force():
    """Does this culm accept [[particles]] external_force? (probe with culm check)"""
    global EXTERNAL_FORCE
    if EXTERNAL_FORCE is None:
        probe = os.path.join(CTX.work, "probe-external-force.toml")
        with open(probe, "w") as f:
            f.write("[simulation]\nduration = 1e-6\n[materials.a]\nyoungs_modulus = 1e9\npoisson = 0.3\n"
                    "density = 1000.0\n[contacts.a-a]\nrestitution = 0.5\nstatic_friction = 0.5\n"
                    "[templates.b]\nmaterial = \"a\"\nradius = 1e-3\n[output]\nenabled = false\n"
                    "[[particles]]\ntemplate = \"b\"\nposition = [0.0, 0.0, 0.0]\n"
                    "external_force = [0.0, 0.0, -1.0]\n")
        r = subprocess.run([CTX.culm, "check", probe], stdin=subprocess.DEVNULL, capture_output=True, text=True)
        EXTERNAL_FORCE = r.returncode == 0
        if not EXTERNAL_FORCE:
            CTX.notes.append("culm has no per-particle `external_force` deck key yet: the culm tubes carry "
                             "gravity only, without Yade's 2 mN tip load (same work per step: the load is one "
                             "constant vector per tip sphere).")
    return EXTERNAL_FORCE


TUBE_GEOMETRY = {}


def w_tube(name):
    cfg = CTX.sizes[name]
    m, rings, steps = cfg["m"], cfg["rings"], cfg["steps"]
    TUBE_GEOMETRY[name] = f"{m}x{rings}"
    n, nb = m * rings, gen_tube.expected_bonds(m, rings)
    deck = os.path.join(CTX.work, f"tube{m}x{rings}.toml")
    cmd = [sys.executable, os.path.join(HERE, "gen_tube.py"), str(m), str(rings), "-o", deck, "--steps", str(steps)]
    if not culm_has_external_force():
        cmd.append("--no-tip-force")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    log(f"{name}: tube {m}x{rings}, {n} spheres, {nb} bonds, {steps} steps")
    dt = 1e-7                                       # as in the Yade deck
    culm_run(name, deck, n, steps, dt, bonds=nb)
    if ("yade", name) in CTX.skip:
        CTX.notes.append(f"yade {name}: left out of this run (--skip)")
    elif "yade" in CTX.peers:
        peer_tube(name, m, rings, steps, n, nb)
    flush_series()
    for s in RESULTS:
        if s.workload != name or not s.ok():
            continue
        if s.code == "culm" and s.extra.get("bonds") not in (None, nb):
            CTX.failures.append(f"{name}: culm created {s.extra.get('bonds')} bonds, expected {nb}")
            log(f"  {name}: culm created {s.extra.get('bonds')} bonds, expected {nb}")
        if s.code == "yade" and s.extra.get("bonds") != str(nb):
            CTX.peer_failures.append(f"{name}: Yade bonded {s.extra.get('bonds')} pairs, expected {nb}")
    if cfg.get("probe"):
        probe_cpus(name, lambda cpu, out: [CTX.culm, "run", deck, "--json", "--quiet", "--threads", "1", "--out", out,
                                           "--set", f"simulation.duration={steps * dt!r}"])


def w_capsules(name):
    cfg = CTX.sizes[name]
    c = cfg["count"]
    n = c[0] * c[1] * c[2]
    deck = os.path.join(CTX.work, f"{name}.toml")
    render(os.path.join(HERE, "decks", f"{name}.toml"), deck,
           {"count": toml_vec(list(c)),
            "x_hi": toml_vec([round(c[0] * CAPSULE_LENGTH, 12), 0.0, 0.0]),
            "y_hi": toml_vec([0.0, round(c[1] * CAPSULE_PITCH, 12), 0.0])})
    log(f"{name}: {n} capsules ({c[0]}x{c[1]}x{c[2]}), {cfg['steps']} steps")
    culm_run(name, deck, n, cfg["steps"], 1e-6)


BALE_PITCH, BALE_LAYER, BALE_DT = 2.6e-3, 3.12e-3, 2.0e-7   # as in bench/decks/bale.toml


def w_bale(name):
    cfg = CTX.sizes[name]
    P, R, Z = cfg["chain"], cfg["rows"], cfg["layers"]
    n = 2 * P * R * Z
    # the chamber: the longer of a chain and a row of chains across, 8 mm to spare; the
    # plunger 0.5 mm above the top layer
    width = round(max(0.0052 + (P - 1) * CAPSULE_LENGTH * 1.005 + 0.005, 0.0015 + (R - 1) * BALE_PITCH + 0.00077)
                  + 0.008, 6)
    top = round(0.00236 + (Z - 1) * BALE_LAYER + 0.00077 + 0.0005, 6)
    deck = os.path.join(CTX.work, f"{name}.toml")
    render(os.path.join(HERE, "decks", "bale.toml"), deck,
           {"x_count": toml_vec([P, R, Z]), "y_count": toml_vec([R, P, Z]), "x_hi": toml_vec([width, 0.0, 0.0]),
            "y_hi": toml_vec([0.0, width, 0.0]), "top": toml_vec([0.0, 0.0, top])})
    log(f"{name}: {n} elements (chains of {P}, {R} across, {Z} + {Z} crossed layers) in a {width} m chamber, "
        f"{cfg['steps']} steps")
    culm_run(name, deck, n, cfg["steps"], BALE_DT)


def bend_cmd(nt, sets, out, seed=None):
    cmd = [CTX.culm, "bend", os.path.join(ROOT, "examples", "internode.toml"), "--json", "--quiet",
           "--threads", str(nt), "--out", out, "--set", "output.enabled=false"]
    for kv in sets:
        cmd += ["--set", kv]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    return cmd


def w_bend(name):
    sets = CTX.sizes[name]["set"]
    log(f"{name}: culm bend examples/internode.toml --set {' --set '.join(sets)}")
    for nt in CTX.threads:
        s = Series(name, "culm", nt, 0, 0)
        run_series(s, lambda rep, nt=nt: bend_cmd(nt, sets, os.path.join(CTX.work, "bend-out")), culm_json_loop(s),
                   parse_for=culm_json_loop)


BATCH = []


def batch_doe(cfg, workers, rep):
    """culm doe over bench/decks/doe16.toml into a fresh folder; returns (rc, wall, logfile)."""
    out = os.path.join(CTX.work, f"doe-w{workers}")
    shutil.rmtree(out, ignore_errors=True)          # a journal would reuse finished runs
    cmd = [CTX.culm, "doe", os.path.join(HERE, "decks", "doe16.toml"), "--out", out, "--workers", str(workers),
           "--json", "--quiet"]
    for kv in cfg.get("doe_set", []):
        cmd += ["--set", kv]
    logfile = os.path.join(CTX.logs, f"bend-batch_doe_w{workers}_r{rep}.log")
    rc, wall, _ = timed(cmd, logfile, cpu=CTX.pin if workers == 1 else None)
    if rc == 0:
        j = last_json(logfile) or {}
        if j.get("ok") != cfg["runs"] or j.get("executed") != cfg["runs"]:
            rc = 99
            with open(logfile, "a") as f:
                f.write(f"\nbench: expected {cfg['runs']} runs executed and ok\n")
    return rc, wall, logfile


def batch_xargs(cfg, par, rep):
    """The same runs as separate culm bend processes (seeds 1..n), par at a time (xargs -P)."""
    script = os.path.join(CTX.work, "bend-batch.sh")
    lines = []
    for k in range(cfg["runs"]):
        cmd = bend_cmd(1, cfg["set"], os.path.join(CTX.work, f"batch-out-{k}"), seed=k + 1)
        lines.append(" ".join("'" + a.replace("'", "'\\''") + "'" for a in cmd)
                     + f" > '{os.path.join(CTX.logs, f'bend-batch-run{k}.log')}' 2>&1")
    with open(script, "w") as f:
        f.write("\n".join(lines) + "\n")
    logfile = os.path.join(CTX.logs, f"bend-batch_xargs_P{par}_r{rep}.log")
    with open(logfile, "w") as out, open(script) as cmds:
        out.write(f"# xargs -P {par} -n 1 sh -c < {script}\n")
        out.flush()
        t0 = time.perf_counter()
        # each line of the script is one complete command; xargs hands one line to each sh
        rc = subprocess.call(["xargs", "-P", str(par), "-d", "\n", "-n", "1", "sh", "-c"],
                             stdin=cmds, stdout=out, stderr=subprocess.STDOUT,
                             preexec_fn=pinned_to(CTX.pin if par == 1 else None))
        return rc, time.perf_counter() - t0, logfile


def w_bend_batch(name):
    cfg = CTX.sizes[name]
    runs = cfg["runs"]
    method = "doe"
    log(f"{name}: {runs} bending runs of a design, one after another vs 2 at a time")
    for par in (1, 2):
        walls, rc = [], 0
        for rep in range(CTX.repeats):
            if method == "doe":
                rc, wall, logfile = batch_doe(cfg, par, rep)
                if rc != 0 and "pending" in open(logfile).read():
                    method = "xargs"        # a culm without `culm doe` yet
                    CTX.notes.append("`culm doe` unavailable: the design's runs were timed as separate "
                                     "`culm bend` processes (xargs -P1 / -P2, seeds 1..n)")
            if method == "xargs":
                rc, wall, logfile = batch_xargs(cfg, par, rep)
            if rc != 0:
                break
            walls.append(wall)
        how = (f"culm doe --workers {par}" if method == "doe" else f"xargs -P{par} culm bend")
        BATCH.append(dict(parallel=par, runs=runs, rc=rc, walls=walls, how=how))
        if rc == 0:
            w = statistics.median(walls)
            log(f"  {how}: {runs} runs in {w:.2f} s ({runs / w:.3g} runs/s)")
        else:
            msg = f"{name} ({how}): FAILED rc={rc} (log {os.path.relpath(logfile, ROOT)})"
            log("  " + msg)
            CTX.failures.append(msg)
    if cfg.get("probe"):
        probe_cpus(name, lambda cpu, out: bend_cmd(1, cfg["set"], out))


TRIAD = []


def bench_binary(name):
    """bench/<name> of culm's build (triad, cores), or None where it was not built."""
    exe = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(CTX.culm))), "bench", name)
    return exe if os.access(exe, os.X_OK) else None


def w_triad():
    """Memory bandwidth of this machine now (bench/triad.cpp): far beyond the caches, and a
    working set of a few MiB (the last-level cache), at each thread count."""
    exe = bench_binary("triad")
    if not exe:
        CTX.notes.append("bench/triad not built: no memory bandwidth figure (cmake --build build --target triad)")
        return
    sizes = [(16, 20), (4, 100)] if CTX.quick else [(256, 20), (4, 200)]
    for nt in CTX.threads:
        for mib, reps in sizes:
            logfile = os.path.join(CTX.logs, f"triad_{mib}MiB_t{nt}.log")
            rc, _, _ = timed([exe, "--threads", str(nt), "--mib", str(mib), "--repeats", str(reps)], logfile,
                             env={"OMP_NUM_THREADS": str(nt)})
            j = last_json(logfile) if rc == 0 else None
            if j:
                TRIAD.append(dict(threads=nt, mib=mib, gbs=j["gb_per_s"]))
                log(f"  triad {mib:4d} MiB x 3, {nt} thread(s): {j['gb_per_s']:.1f} GB/s")
            else:
                CTX.notes.append(f"triad {mib} MiB at {nt} thread(s) failed (log {os.path.relpath(logfile, ROOT)})")


CORES = []


def w_cores(when):
    """Arithmetic speed of each CPU, alone and all at once (bench/cores.cpp), at the start and
    at the end of the run: on a virtual machine the CPUs need not be equal or independent, and
    what they give changes over an hour."""
    exe = bench_binary("cores")
    if not exe:
        if when == "start":
            CTX.notes.append("bench/cores not built: no CPU speed figure (cmake --build build --target cores)")
        return
    logfile = os.path.join(CTX.logs, f"cores_{when}.log")
    rc, _, _ = timed([exe, "--seconds", "0.2" if CTX.quick else "1"], logfile)
    j = last_json(logfile) if rc == 0 else None
    if not j:
        CTX.notes.append(f"bench/cores failed at the {when} (log {os.path.relpath(logfile, ROOT)})")
        return
    CORES.append(dict(when=when, cpus=j["cpus"], alone=j["alone_gflops"], together=j["together_gflops"]))
    log(f"  cores ({when}): alone {j['alone_gflops']} Gflop/s, together {j['together_gflops']}")


PROBES = []


def probe_cpus(name, make_cmd):
    """The workload itself at 1 thread, pinned to each CPU: one CPU at a time, then every CPU
    at once (one process each). bench/cores times arithmetic in registers; this times the
    workload's own mix of arithmetic and cache traffic, next to its 2-thread or 2-worker run,
    and so bounds what a second thread can give on this machine now. make_cmd(cpu, out) -> argv."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return

    def start(cpu, tag):
        logfile = os.path.join(CTX.logs, f"probe_{name}_{tag}_cpu{cpu}.log")
        cmd = make_cmd(cpu, os.path.join(CTX.work, f"probe-out-{cpu}"))
        f = open(logfile, "w")
        f.write(log_header(cmd, cpu))
        f.flush()
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT,
                                preexec_fn=pinned_to(cpu))
        return proc, f, logfile

    def loop_seconds(proc, f, logfile):
        rc = proc.wait()
        f.close()
        j = last_json(logfile) if rc == 0 else None
        return (j or {}).get("wall_s"), logfile

    alone = [loop_seconds(*start(c, "alone")) for c in cpus]
    started = [start(c, "together") for c in cpus]
    together = [loop_seconds(*x) for x in started]
    bad = [lf for t, lf in alone + together if not t]
    if bad:
        CTX.notes.append(f"per-CPU probe of {name} failed (log {os.path.relpath(bad[0], ROOT)})")
        return
    p = dict(workload=name, cpus=cpus, alone=[t for t, _ in alone], together=[t for t, _ in together])
    PROBES.append(p)
    log(f"  {name} per CPU, 1 thread: alone {', '.join(f'{t:.3f}' for t in p['alone'])} s, together "
        f"{', '.join(f'{t:.3f}' for t in p['together'])} s; ceiling {probe_ceiling(p):.2f} x")


def probe_ceiling(p):
    """The sum of the CPUs' rates together over the rate alone of the CPU the 1-thread runs
    took (the pinned one; unpinned: the fastest)."""
    alone = dict(zip(p["cpus"], p["alone"]))
    base = 1.0 / alone[CTX.pin] if CTX.pin in alone else max(1.0 / t for t in p["alone"])
    return sum(1.0 / t for t in p["together"]) / base


# ---------------------------------------------------------------------------- report -----
def fmt_rate(x):
    return f"{x:.3g}" if x else "-"


def report():
    out = []
    mode = "quick (tiny sizes: checks that the benchmark runs, not a measurement)" if CTX.quick else "full"
    out.append("# culm throughput benchmark")
    out.append("")
    out.append(f"- mode: {mode}; {CTX.repeats} run(s) per configuration, median of whole-process wall time")
    out.append(f"- date: {time.strftime('%Y-%m-%d %H:%M:%S %Z')}; host: {os.uname().nodename}, "
               f"{os.cpu_count()} CPUs; culm: {culm_version()}")
    out.append(f"- peers: {', '.join(peer_versions()) or 'none run'}")
    omp = " ".join(f"{k}={v}" for k, v in sorted(os.environ.items()) if k.startswith(("OMP_", "GOMP_")))
    out.append(f"- load average (1 min) at start / end: {LOAD[0]:.2f} / {os.getloadavg()[0]:.2f} "
               f"(other work on the machine distorts the figures); OpenMP environment: {omp or 'defaults'}")
    out.append("- 1-thread / 1-rank runs, and the batch's runs one after another, pinned to "
               + (f"CPU {CTX.pin} (--pin-cpu)" if CTX.pin is not None else "no CPU (--pin-cpu none)")
               + "; 2 threads / ranks unpinned")
    out.append("- element-steps/s = elements x steps / median wall (start-up included); loop = the code's own "
               "time-loop rate (culm --json element_steps_per_s, LAMMPS/LIGGGHTS 'Loop time', Yade O.run)")
    out.append("- culm/peer: ratio of element-steps/s at the same thread/rank count (loop ratio in brackets)"
               + (f"; culm-ref: the same runs with {CTX.ref_culm} (--ref-culm)" if CTX.ref_culm else ""))
    out.append("")
    out.append("| workload | elements | steps | code | threads/ranks | wall median [min-max] s | element-steps/s "
               "| loop element-steps/s | culm/peer |")
    out.append("| --- | ---: | ---: | --- | ---: | --- | ---: | ---: | ---: |")
    culm_of = {(s.workload, s.np): s for s in RESULTS if s.code == "culm" and s.ok()}
    for s in RESULTS:
        if s.workload.startswith("bend-batch"):
            continue
        if not s.ok():
            out.append(f"| {s.workload} | {s.elements or '-'} | {s.steps or '-'} | {s.code} | {s.np} | "
                       f"FAILED (rc {s.rc}, {s.log}) | - | - | - |")
            continue
        ratio = "-"
        c = culm_of.get((s.workload, s.np))
        if s.code != "culm" and c:
            ratio = f"{c.rate() / s.rate():.2f}"
            if c.loop_rate() and s.loop_rate():
                ratio += f" ({c.loop_rate() / s.loop_rate():.2f})"
        steps = s.steps
        extra = ""
        if s.bonds:
            extra = f" ({TUBE_GEOMETRY.get(s.workload, '?')}, {s.bonds} bonds)"
        out.append(f"| {s.workload}{extra} | {s.elements} | {steps} | {s.code} | {s.np} | "
                   f"{s.wall():.3f} [{min(s.walls):.3f}-{max(s.walls):.3f}] | {fmt_rate(s.rate())} | "
                   f"{fmt_rate(s.loop_rate())} | {ratio} |")
    caps = [s for s in RESULTS if s.code == "culm" and s.ok() and s.workload.startswith("capsules")]
    if caps:
        out += ["", "Cost per element-step against size (culm, capsules):", "",
                "| workload | elements | threads | ns per element-step (wall) | ns per element-step (loop) |",
                "| --- | ---: | ---: | ---: | ---: |"]
        for s in caps:
            lr = s.loop_rate()
            out.append(f"| {s.workload} | {s.elements} | {s.np} | {1e9 / s.rate():.1f} | "
                       f"{(1e9 / lr) if lr else float('nan'):.1f} |")
    if BATCH:
        out += ["", "Bending runs of a design (16 in the full benchmark; one thread per run):", "",
                "| runs | how | at a time | wall median [min-max] s | runs/s | speed-up |",
                "| ---: | --- | ---: | --- | ---: | ---: |"]
        base = None
        for b in BATCH:
            if b["rc"] != 0 or not b["walls"]:
                out.append(f"| {b['runs']} | {b['how']} | {b['parallel']} | FAILED (rc {b['rc']}) | - | - |")
                continue
            w = statistics.median(b["walls"])
            if b["parallel"] == 1:
                base = w
            sp = f"{base / w:.2f}" if base else "-"
            out.append(f"| {b['runs']} | {b['how']} | {b['parallel']} | {w:.2f} [{min(b['walls']):.2f}-{max(b['walls']):.2f}] | "
                       f"{b['runs'] / w:.3g} | {sp} |")
    if TRIAD:
        out += ["", "Memory bandwidth (bench/triad: a[i] = b[i] + s c[i], 24 bytes per index, best of the repeats):",
                "", "| arrays | threads | GB/s |", "| --- | ---: | ---: |"]
        for t in TRIAD:
            out.append(f"| 3 x {t['mib']} MiB | {t['threads']} | {t['gbs']:.1f} |")
    if CORES:
        out += ["", "CPU arithmetic speed (bench/cores: independent multiply-adds in registers, one pinned thread "
                "per CPU, alone and all at once). ceiling = the most 2 threads of a compute-bound loop can give "
                "over 1 thread on the fastest CPU: the sum of the CPUs' speeds together over the fastest alone.",
                "", "| when | CPU | alone Gflop/s | together Gflop/s |", "| --- | ---: | ---: | ---: |"]
        for c in CORES:
            for cpu, a, t in zip(c["cpus"], c["alone"], c["together"]):
                out.append(f"| {c['when']} | {cpu} | {a:.2f} | {t:.2f} |")
        for c in CORES:
            if c["alone"] and max(c["alone"]) > 0:
                out.append(f"| {c['when']} | ceiling | | {sum(c['together']) / max(c['alone']):.2f} x |")
    if PROBES:
        out += ["", "Each CPU on the workload itself (culm at 1 thread, pinned; its time loop in s, one CPU at a time, "
                "then all at once, one process each). ceiling = the sum of the CPUs' rates together over the rate alone "
                "of the 1-thread runs' CPU (pinned; unpinned: the fastest): the most 2 threads or 2 workers can give "
                "over those runs now; "
                "measured = the speed-up of this run (tube: 1 -> 2 threads; the batch: 1 -> 2 workers).", "",
                "| workload | CPU | alone s | together s |", "| --- | ---: | ---: | ---: |"]
        for p in PROBES:
            for cpu, a, t in zip(p["cpus"], p["alone"], p["together"]):
                out.append(f"| {p['workload']} | {cpu} | {a:.3g} | {t:.3g} |")
        for p in PROBES:
            got = "-"
            if p["workload"].startswith("bend-batch"):
                ws = [statistics.median(b["walls"]) for b in BATCH if b["rc"] == 0 and b["walls"]]
                if len(ws) == 2:
                    got = f"{ws[0] / ws[1]:.2f} x"
            else:
                c = {s.np: s for s in RESULTS if s.workload == p["workload"] and s.code == "culm" and s.ok()}
                if 1 in c and 2 in c:
                    got = f"{c[2].rate() / c[1].rate():.2f} x"
            out.append(f"| {p['workload']} | ceiling / measured | {probe_ceiling(p):.2f} x | {got} |")
    ph = [s for s in RESULTS if s.code == "culm" and s.ok() and s.phases]
    if ph:
        out += ["", "Where culm's time goes (--json phases, share of the time loop; median run): integrate = first "
                "half kick and drift, neighbours = list builds (and reference shifts instead of a build), pairs = particle contacts, bonds, finish = gather, "
                "geometry contacts, second kick; sweep = pairs, bonds and finish in one pass over the particles (one thread). Bytes per element-step: culm's own bytes/element (its stores, "
                "lists and history: every array is read or written at least once per step, so this is a lower "
                "bound of the traffic), times the loop rate = the bandwidth it needs at least.", "",
                "| workload | threads | integrate | neighbours (builds, shifts) | pairs | bonds | finish | sweep "
                "| bytes/element-step | GB/s at least | triad GB/s |",
                "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for s in ph:
            p = s.phases[len(s.phases) // 2]
            keys = ["integrate_s", "neighbours_s", "pairs_s", "bonds_s", "finish_s", "sweep_s"]
            tot = sum(p.get(k, 0) for k in keys) or 1.0
            sh = [f"{100 * p.get(k, 0) / tot:.0f} %" for k in keys]
            sh[1] += f" ({p.get('neighbour_builds', '?')}, {p.get('neighbour_shifts', '?')})"
            bpe = statistics.median(s.bytes) / s.elements if s.bytes and s.elements else None
            lr = s.loop_rate()
            tri = [t["gbs"] for t in TRIAD if t["threads"] == s.np and t["mib"] >= 16]
            cells = sh + [f"{bpe:.0f}" if bpe else "-", f"{bpe * lr / 1e9:.1f}" if bpe and lr else "-",
                          f"{tri[0]:.1f}" if tri else "-"]
            out.append(f"| {s.workload} | {s.np} | " + " | ".join(cells) + " |")
    mem = [s for s in RESULTS if s.code == "culm" and s.ok() and s.bytes and s.np == CTX.threads[0]]
    if mem:
        out += ["", f"Memory (culm, {CTX.threads[0]} thread(s)): `bytes` from --json (stores, lists, history) and "
                "the process's max RSS (GNU time)" + ("" if CTX.gnu_time else ": /usr/bin/time missing, RSS not measured"),
                "", "| workload | elements | bytes | bytes/element | max RSS MiB | RSS bytes/element |",
                "| --- | ---: | ---: | ---: | ---: | ---: |"]
        for s in mem:
            b = statistics.median(s.bytes)
            rss = statistics.median(s.rss) * 1024 if s.rss else None
            out.append(f"| {s.workload} | {s.elements} | {b:.0f} | {b / s.elements:.0f} | "
                       f"{(rss / 2**20) if rss else float('nan'):.1f} | {(rss / s.elements) if rss else float('nan'):.0f} |")
    if CTX.notes or CTX.peer_failures or CTX.failures:
        out += ["", "Notes:", ""]
        out += [f"- {n}" for n in CTX.notes]
        out += [f"- peer failure: {f}" for f in CTX.peer_failures]
        out += [f"- culm FAILURE: {f}" for f in CTX.failures]
    out.append("")
    return "\n".join(out)


def culm_version():
    try:
        return subprocess.run([CTX.culm, "--version"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def peer_versions():
    v = []
    for p in CTX.peers:
        pkg = {"lammps": "lammps", "liggghts": "liggghts", "yade": "yade"}[p]
        r = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", pkg], capture_output=True, text=True)
        v.append(f"{p} {r.stdout.strip() or '(version unknown)'}")
    return v


# ----------------------------------------------------------------------------------------
CTX = None
LOAD = []
RUNNERS = {
    "settle-dense": w_settle, "settle-fall": w_settle, "settle-mesh": w_settle_mesh, "tube12x11": w_tube, "tube12x100": w_tube,
    "bend-internode": w_bend, "capsules-2e4": w_capsules, "capsules-2e5": w_capsules,
    "bend-batch": w_bend_batch, "bale-m": w_bale, "bale-l": w_bale,
}


def main():
    global CTX
    ap = argparse.ArgumentParser(description="culm throughput benchmark (see bench/README.md)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, one run each (CI)")
    ap.add_argument("--skip-peers", action="store_true", help="culm only")
    ap.add_argument("--culm", default=os.path.join(ROOT, "build", "cli", "culm"), help="culm binary")
    ap.add_argument("--ref-culm", help="a second culm binary (another build) run beside every culm series as "
                                       "culm-ref, interleaved; the ratio column gives culm/culm-ref")
    ap.add_argument("--repeats", type=int, help="runs per configuration (default 3, quick 1)")
    ap.add_argument("--only", help="comma-separated workloads: " + ",".join(WORKLOADS))
    ap.add_argument("--threads", default="1,2", help="thread / rank counts (default 1,2)")
    ap.add_argument("--report", default=os.path.join(HERE, "results", "latest.md"))
    ap.add_argument("--pin-cpu", default="first",
                    help="CPU of the 1-thread runs: first (of those allowed, the default), a CPU number, or none")
    ap.add_argument("--skip", default="", help="peer runs to leave out, CODE:WORKLOAD,... (e.g. yade:settle-fall)")
    args = ap.parse_args()
    CTX = Ctx(args)
    if not os.access(CTX.culm, os.X_OK):
        sys.exit(f"bench: no culm binary at {CTX.culm} (build it, or pass --culm)")
    os.makedirs(CTX.work, exist_ok=True)
    os.makedirs(CTX.logs, exist_ok=True)
    selected = args.only.split(",") if args.only else WORKLOADS
    for w in selected:
        if w not in RUNNERS:
            sys.exit(f"bench: unknown workload {w} (one of {', '.join(WORKLOADS)})")
    if not args.skip_peers:
        for code, exe in PEER_BINARIES.items():
            if shutil.which(exe):
                CTX.peers.append(code)
        if any(c in CTX.peers for c in ("lammps", "liggghts")) and not shutil.which("mpirun") and max(CTX.threads) > 1:
            CTX.notes.append("mpirun missing: LAMMPS/LIGGGHTS run at 1 rank only")
    log(f"culm bench ({'quick' if CTX.quick else 'full'}): culm {culm_version()}; peers: "
        f"{', '.join(CTX.peers) or 'none'}; threads {CTX.threads}; {CTX.repeats} run(s) each")
    t0 = time.perf_counter()
    LOAD.append(os.getloadavg()[0])
    w_triad()
    w_cores("start")
    for w in selected:
        try:
            RUNNERS[w](w)
            flush_series()
        except Exception as e:  # a broken generator or deck is a culm-side failure
            PENDING.clear()
            CTX.failures.append(f"{w}: {type(e).__name__}: {e}")
            log(f"  {w}: ERROR {type(e).__name__}: {e}")
    w_cores("end")
    text = report()
    os.makedirs(os.path.dirname(os.path.abspath(args.report)), exist_ok=True)
    with open(args.report, "w") as f:
        f.write(text)
    print()
    print(text)
    log(f"bench: {time.perf_counter() - t0:.1f} s; report written to {os.path.relpath(args.report, os.getcwd())}")
    if CTX.failures:
        log(f"bench: {len(CTX.failures)} culm workload(s) FAILED")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
