#!/usr/bin/env python3
"""Issue 32's re-baseline rule, checked: every figure of a multi-trial run moves by less than
a tenth of its Monte Carlo error between two builds.

Reads `trials.csv` of two `navtwin run SCENARIO --trials N --out DIR` runs of the same
scenario, seed and size (one per build) and prints, per figure (column), the Markdown row of
docs/performance.md's delta tables:

    figure | before (trial 0) | after | Δ | MC SE | Δ/SE | max over trials |Δ|/SE | Δ of the mean / (SE/√n)

The MC error of a figure is the sample standard deviation (n − 1) of that figure over the
before run's trials: the spread of one run's figure from seed to seed. A figure that does
not vary over the trials (SE 0) must not move at all. Exits 1 when any ratio reaches the
limit (default 0.1), 2 when the two runs do not have the same trials and figures.

Usage: python3 scripts/perf/rebaseline.py BEFORE_DIR AFTER_DIR [--limit 0.1]
"""

import csv
import math
import pathlib
import sys


def read(directory):
    """trials.csv as (figure names, {trial: {figure: value}}), non-numeric cells as None."""
    with open(pathlib.Path(directory) / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    names = [n for n in rows[0].keys() if n not in ("trial", "seed")] if rows else []
    out = {}
    for row in rows:
        values = {}
        for n in names:
            try:
                values[n] = float(row[n])
            except (TypeError, ValueError):
                values[n] = None
        out[(row["trial"], row["seed"])] = values
    return names, out


def sd(xs):
    """Sample standard deviation (n − 1); 0 for fewer than two values."""
    if len(xs) < 2:
        return 0.0
    m = sum(xs) / len(xs)
    return math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))


def main(argv):
    args = [a for a in argv if not a.startswith("--")]
    limit = 0.1
    if "--limit" in argv:
        limit = float(argv[argv.index("--limit") + 1])
        args.remove(argv[argv.index("--limit") + 1])
    if len(args) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    names_b, before = read(args[0])
    names_a, after = read(args[1])
    if names_b != names_a or sorted(before) != sorted(after):
        print("the runs differ in their trials or figures", file=sys.stderr)
        return 2
    trials = sorted(before, key=lambda k: int(k[0]))
    print("| figure | before (trial 0) | after | Δ | MC SE (SD over trials) | Δ/SE "
          "| max over trials of abs(Δ)/SE | Δ of the mean / (SD/√n) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    worst, moved, failed = (0.0, ""), 0, []
    for name in names_b:
        pairs = [(before[t][name], after[t][name]) for t in trials]
        pairs = [(b, a) for b, a in pairs if b is not None and a is not None]
        if not pairs:
            continue
        se = sd([b for b, _ in pairs])
        deltas = [a - b for b, a in pairs]
        if any(d != 0.0 for d in deltas):
            moved += 1
        b0, a0 = pairs[0]
        n = len(pairs)
        mean_delta = sum(deltas) / n
        if se > 0.0:
            ratio0 = abs(a0 - b0) / se
            ratio_max = max(abs(d) for d in deltas) / se
            ratio_mean = abs(mean_delta) / (se / math.sqrt(n))
        else:
            ratio0 = ratio_max = ratio_mean = 0.0 if all(d == 0.0 for d in deltas) else math.inf
        top = max(ratio0, ratio_max, ratio_mean)
        if top > worst[0]:
            worst = (top, name)
        if top >= limit:
            failed.append(name)
        print(f"| {name} | {b0:.9g} | {a0:.9g} | {a0 - b0:+.2e} | {se:.3g} | {ratio0:.1e} "
              f"| {ratio_max:.1e} | {ratio_mean:.1e} |")
    print()
    print(f"{moved} of {len(names_b)} figures moved over {len(trials)} trials; the largest "
          f"ratio {worst[0]:.2e} ({worst[1] or '-'}); limit {limit}: "
          f"{'FAILED: ' + ', '.join(failed) if failed else 'every figure within it'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
