#!/usr/bin/python3
"""How many replicates a screening needs for a stable significant set.

    /usr/bin/python3 tools/replicate_study.py DESIGN.csv RESULTS.csv [RESULTS.csv ...] \\
        [--factors K] [--alpha 0.05] [--r 1 2 3]

DESIGN.csv is a doe folder's design-*.csv (or any +-1 table with a header), RESULTS.csv
one or more results.csv of `culm doe` runs of that design with replicates over seeds (the
rows are matched by `run`, the replicates by `seed`). The first K columns are the factors,
the rest dummies. The seeds are split into disjoint groups of r (in the order of the seeds),
and for each group the effects of the row means are tested as `culm doe` does
(docs/model.md 7.2 and 7.4): against the dummies' S with df = N - 1 (the paper's test), and
for r >= 2 against the pure error of the replicates. Prints, per r, the significant set of
every group and how often each factor is significant.
"""
import argparse
import csv
import math
import sys


def t_cdf(t, df):
    """Student's t distribution function by Simpson's rule on the density (1e-10 here)."""
    if t < 0:
        return 1 - t_cdf(-t, df)
    c = math.exp(math.lgamma((df + 1) / 2) - math.lgamma(df / 2)) / math.sqrt(df * math.pi)
    n = 2000
    h = t / n
    s = 0.0
    for i in range(n + 1):
        x = i * h
        w = 1 if i in (0, n) else (4 if i % 2 else 2)
        s += w * c * (1 + x * x / df) ** (-(df + 1) / 2)
    return 0.5 + s * h / 3


def t_crit(alpha, df):
    lo, hi = 0.0, 100.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < 1 - alpha / 2:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def read_design(path):
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    header = rows[0]
    first = 1 if header[0] in ("run", "row") else 0
    return header[first:], [[int(float(v)) for v in r[first:]] for r in rows[1:]]


def read_results(paths):
    y = {}  # (run, seed) -> F_B
    for p in paths:
        with open(p, newline="") as f:
            for r in csv.DictReader(f):
                if r.get("status") == "ok" and r.get("F_B_N"):
                    y[(int(r["run"]), int(r["seed"]))] = float(r["F_B_N"])
    return y


def analyse(x, k, rows, alpha):
    n = len(x)
    means = [sum(r) / len(r) for r in rows]
    effects = [sum(x[i][j] * means[i] for i in range(n)) / n for j in range(len(x[0]))]
    s_dummy = math.sqrt(sum(e * e for e in effects[k:]) / (len(effects) - k))
    sig_dummy = [j for j in range(k) if abs(effects[j]) / s_dummy > t_crit(alpha, n - 1)]
    sig_pure = None
    df = sum(len(r) - 1 for r in rows)
    if df > 0:
        ss = sum(sum((v - m) ** 2 for v in r) for r, m in zip(rows, means))
        s = math.sqrt(ss / df)
        s_pure = s * math.sqrt(sum(1 / len(r) for r in rows)) / n
        tc = t_crit(alpha, df)
        sig_pure = [j for j in range(k) if abs(effects[j]) / s_pure > tc]
        return effects, s_dummy, s_pure, sig_dummy, sig_pure
    return effects, s_dummy, float("nan"), sig_dummy, sig_pure


def jaccard(sets):
    """Mean Jaccard index |A & B| / |A | B| over the pairs of sets (1: all the same)."""
    pairs = [(a, b) for i, a in enumerate(sets) for b in sets[i + 1:]]
    if not pairs:
        return float("nan")
    return sum(len(set(a) & set(b)) / max(1, len(set(a) | set(b))) for a, b in pairs) / len(pairs)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("design")
    ap.add_argument("results", nargs="+")
    ap.add_argument("--factors", type=int, required=True)
    ap.add_argument("--alpha", type=float, default=0.05)
    ap.add_argument("--r", type=int, nargs="+", default=[1, 2, 3])
    a = ap.parse_args(argv[1:])
    names, x = read_design(a.design)
    y = read_results(a.results)
    seeds = sorted({s for (_, s) in y})
    runs = len(x)
    seeds = [s for s in seeds if all((i + 1, s) in y for i in range(runs))]
    print("seeds with every row: %s" % seeds)
    k = a.factors
    for r in a.r:
        groups = [seeds[g:g + r] for g in range(0, len(seeds) - r + 1, r)]
        count_d = [0] * k
        count_p = [0] * k
        sets_d, sets_p = [], []
        for grp in groups:
            rows = [[y[(i + 1, s)] for s in grp] for i in range(runs)]
            e, sd, sp, sig_d, sig_p = analyse(x, k, rows, a.alpha)
            for j in sig_d:
                count_d[j] += 1
            sets_d.append(tuple(sig_d))
            line = "r = %d seeds %s: S = %.3g N, dummies' test: %d significant {%s}" % (
                r, grp, sd, len(sig_d), ", ".join(names[j] for j in sig_d))
            if sig_p is not None:
                for j in sig_p:
                    count_p[j] += 1
                sets_p.append(tuple(sig_p))
                line += "; S_pure = %.3g N, pure error's test: %d {%s}" % (
                    sp, len(sig_p), ", ".join(names[j] for j in sig_p))
            print(line)
        print("r = %d: %d groups; dummies' test: %d distinct sets (mean Jaccard %.2f); in every group: {%s}" % (
            r, len(groups), len(set(sets_d)), jaccard(sets_d),
            ", ".join(names[j] for j in range(k) if count_d[j] == len(groups))))
        print("   dummies' test, groups in which each factor is significant: %s" % ", ".join(
            "%s %d" % (names[j], count_d[j]) for j in range(k) if count_d[j]))
        if sets_p:
            print("   pure error: %d distinct sets (mean Jaccard %.2f); in every group: {%s}; counts: %s" % (
                len(set(sets_p)), jaccard(sets_p), ", ".join(names[j] for j in range(k) if count_p[j] == len(groups)),
                ", ".join("%s %d" % (names[j], count_p[j]) for j in range(k) if count_p[j])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
