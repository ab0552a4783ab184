"""Per-call cost of navtwin.register against scikit-surgerycore's orthogonal_procrustes.

Both register the same 36 point pairs (the mock-up's count: a random layout in a 120 mm
cube, a random rigid motion, 0.1 mm noise) in the same process; the time per call
includes everything a Python caller pays: argument checks, the array copies in and out,
the call itself. Each side is timed in R rounds of N calls (timeit), the best round
kept (the least disturbed by other work on the machine), and the median round printed
too. Usage:

    .venv/bin/python python/bench/bench_register.py [--rounds R] [--calls N]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import timeit

import numpy as np
from scipy.spatial.transform import Rotation

import navtwin
import sksurgerycore
from sksurgerycore.algorithms.procrustes import orthogonal_procrustes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=20000)
    a = ap.parse_args()
    g = np.random.default_rng(2021)
    moving = g.uniform(-60.0, 60.0, (36, 3))
    r = Rotation.from_rotvec(g.normal(0.0, 0.7, 3)).as_matrix()
    fixed = moving @ r.T + g.uniform(-200.0, 200.0, 3) + g.normal(0.0, 0.1, (36, 3))

    r1, t1, fre1 = navtwin.register(fixed, moving)
    r2, t2, fre2 = orthogonal_procrustes(fixed, moving)
    assert np.allclose(r1, r2, atol=1e-9) and np.allclose(t1, t2.ravel(), atol=1e-9)
    assert abs(fre1 - fre2) < 1e-9

    def per_call(f, calls):
        rounds = timeit.repeat(f, number=calls, repeat=a.rounds)
        return min(rounds) / calls, statistics.median(rounds) / calls

    ours = per_call(lambda: navtwin.register(fixed, moving), a.calls)
    # orthogonal_procrustes is ~20x slower: fewer calls give rounds of similar length.
    theirs = per_call(lambda: orthogonal_procrustes(fixed, moving), max(a.calls // 20, 1))
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"scikit-surgerycore {getattr(sksurgerycore, '__version__', '?')}"
    )
    print(f"navtwin.register              best {ours[0] * 1e6:7.2f} us   median {ours[1] * 1e6:7.2f} us")
    print(f"orthogonal_procrustes         best {theirs[0] * 1e6:7.2f} us   median {theirs[1] * 1e6:7.2f} us")
    print(f"ratio (best / median)         {theirs[0] / ours[0]:.1f}x / {theirs[1] / ours[1]:.1f}x")


if __name__ == "__main__":
    main()
