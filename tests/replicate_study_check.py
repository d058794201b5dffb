#!/usr/bin/python3
"""tools/replicate_study.py on a synthetic PB-8 screening with known effects and noise.

Usage: replicate_study_check.py tools/replicate_study.py

Columns 1-3 are factors with effects 4, 0 and 0 N, columns 4-7 dummies; every run has
normal noise of sd 0.5 N (seeded). With r = 2 replicates the pure error's test (df = 8,
S_pure = 0.5 / 4 = 0.125 N: t about 32 for the first factor) must find the first factor in
every one of the 4 groups of 8 seeds, and the t quantiles must be Student's
(t(0.975, 7) = 2.365, t(0.975, 8) = 2.306, within 1e-3). Exit 1 on a failure.
"""
import importlib.util
import os
import random
import subprocess
import sys
import tempfile


def main(argv):
    tool = argv[1]
    spec = importlib.util.spec_from_file_location("replicate_study", tool)
    rs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rs)
    ok = abs(rs.t_crit(0.05, 7) - 2.365) < 1e-3 and abs(rs.t_crit(0.05, 8) - 2.306) < 1e-3
    g = [1, 1, 1, -1, 1, -1, -1]  # Plackett-Burman's generator for N = 8
    x = [[g[(i - j) % 7] for j in range(7)] for i in range(7)] + [[-1] * 7]
    rng = random.Random(2026)
    with tempfile.TemporaryDirectory() as d:
        with open(os.path.join(d, "design.csv"), "w") as f:
            f.write("A,B,C,D,E,F,G\n" + "".join(",".join("%+d" % v for v in r) + "\n" for r in x))
        with open(os.path.join(d, "results.csv"), "w") as f:
            f.write("run,seed,F_B_N,status\n")
            for seed in range(1, 9):
                for i, r in enumerate(x):
                    f.write("%d,%d,%r,ok\n" % (i + 1, seed, 100 + 4 * r[0] + rng.gauss(0, 0.5)))
        out = subprocess.run([sys.executable, tool, os.path.join(d, "design.csv"), os.path.join(d, "results.csv"),
                              "--factors", "3", "--r", "1", "2"], capture_output=True, text=True, check=True).stdout
    print(out)
    line = [l for l in out.splitlines() if l.strip().startswith("pure error:")]
    ok = ok and len(line) == 1 and "in every group: {A" in line[0]
    ok = ok and "r = 2: 4 groups" in out and "r = 1: 8 groups" in out
    print("ok" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
