#!/usr/bin/env python3
"""Times the Python peers of navtwin's core solvers on the inputs of core/benches.

- registration of 36 points: numpy code as a thesis writes it (Arun's SVD with the
  reflection guard, residuals and FRE) and scikit-surgerycore's orthogonal_procrustes;
- pivot calibration of 1000 poses: scikit-surgerycalibration's pivot_calibration (its
  default, the algebraic one-step least squares of Yaniv 2015).

The inputs are the benches' own (core/benches/registration.rs builds them the same way),
so the per-call times compare with `cargo bench -p navtwin-core`. Prints one line per peer:
name, median seconds per call, best seconds per call, and a check of the result.

With --compare it makes the ratios in one run: the peers, then navtwin's criterion benches
of the same work (`cargo bench -p navtwin-core --bench registration`, filtered to the
benches compared, their estimates read back from target/criterion), then the peers again, and
prints each peer's time (the faster of its two rounds' medians and its best call) against
navtwin's, with the ratios.

Usage: python3 scripts/perf/peers.py [--compare]   (needs numpy, scikit-surgerycore,
scikit-surgerycalibration; see docs/performance.md)
"""

import json
import math
import os
import pathlib
import re
import subprocess
import sys
import timeit

# OpenBLAS reads these when numpy loads; set for another machine, they slow it here.
for _var in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
    os.environ.pop(_var, None)

import numpy as np  # noqa: E402
from sksurgerycalibration.algorithms.pivot import pivot_calibration  # noqa: E402
from sksurgerycore.algorithms.procrustes import orthogonal_procrustes  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]

# Peer -> the navtwin bench doing the same work (criterion id).
PAIRS = {
    "numpy_thesis_svd_register_36": "registration/svd/36",
    "sksurgerycore_orthogonal_procrustes_36": "registration/svd/36",
    "sksurgerycalibration_pivot_calibration_1000": "pivot/1000_poses",
}
# Shown too, without a peer: the fit alone.
EXTRA = ["registration/qcp_fit/36"]


def points(n):
    """The benches' deterministic spread of n points in a 100x100x70 mm block."""
    return np.array(
        [[(i * 37.3) % 100.0, (i * 61.7) % 100.0, (i * 23.9) % 70.0] for i in range(n)]
    )


def rotation(rx, ry, rz):
    """Rotation matrix of the rotation vector (rx, ry, rz) (Rodrigues)."""
    v = np.array([rx, ry, rz], dtype=float)
    theta = np.linalg.norm(v)
    if theta == 0.0:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * kx @ kx


def thesis_register(fixed, moving):
    """Paired-point registration as thesis code writes it: Arun 1987 with the guard."""
    cf = fixed.mean(axis=0)
    cm = moving.mean(axis=0)
    h = (moving - cm).T @ (fixed - cf)
    u, _, vt = np.linalg.svd(h)
    r = vt.T @ u.T
    if np.linalg.det(r) < 0:
        vt[2, :] *= -1
        r = vt.T @ u.T
    t = cf - r @ cm
    residuals = np.linalg.norm(fixed - (moving @ r.T + t), axis=1)
    fre = math.sqrt(np.mean(residuals**2))
    return r, t, residuals, fre


def pivot_poses(n):
    """The benches' 1000 rocking poses (tip (2, -3, 140), pivot (100, 50, -1200))."""
    tip = np.array([2.0, -3.0, 140.0])
    pivot = np.array([100.0, 50.0, -1200.0])
    out = np.zeros((n, 4, 4))
    for i in range(n):
        phi = i * 0.37
        axis = np.array([math.cos(phi), math.sin(phi), 0.0])
        r = rotation(*(axis * (0.2 + 0.3 * ((i % 7) / 7.0))))
        t = pivot - r @ tip + np.array([math.sin(i), math.cos(i * 1.3), 0.0]) * 0.05
        out[i, :3, :3] = r
        out[i, :3, 3] = t
        out[i, 3, 3] = 1.0
    return out


def timed(out, name, fn, number, check):
    """Median and best of 7 repeats of `number` calls, per call: printed, kept in `out`."""
    runs = timeit.repeat(fn, number=number, repeat=7)
    per = sorted(r / number for r in runs)
    print(f"{name}\t{per[len(per) // 2]:.6e}\t{per[0]:.6e}\t{check}", flush=True)
    out[name] = (per[len(per) // 2], per[0])


def run_peers():
    """Times every peer; returns {name: (median, best)} in seconds per call."""
    out = {}
    moving = points(36)
    t_true = rotation(0.3, -0.2, 1.1)
    fixed = moving @ t_true.T + np.array([10.0, -20.0, 30.0])
    r, _, _, fre = thesis_register(fixed, moving)
    timed(
        out,
        "numpy_thesis_svd_register_36",
        lambda: thesis_register(fixed, moving),
        2000,
        f"rot_err={np.abs(r - t_true).max():.1e} fre={fre:.1e}",
    )
    r, _, fre = orthogonal_procrustes(fixed, moving)
    timed(
        out,
        "sksurgerycore_orthogonal_procrustes_36",
        lambda: orthogonal_procrustes(fixed, moving),
        2000,
        f"rot_err={np.abs(r - t_true).max():.1e} fre={fre:.1e}",
    )
    poses = pivot_poses(1000)
    offset, pivot, rms = pivot_calibration(poses)
    timed(
        out,
        "sksurgerycalibration_pivot_calibration_1000",
        lambda: pivot_calibration(poses),
        50,
        f"tip={np.round(offset.ravel(), 4).tolist()} pivot={np.round(pivot.ravel(), 4).tolist()}"
        f" rms={float(rms):.4f}",
    )
    print(f"# numpy {np.__version__}, python {sys.version.split()[0]}", flush=True)
    return out


def navtwin_benches():
    """Runs navtwin's benches of the compared work; returns {criterion id: seconds per call}."""
    ids = sorted(set(PAIRS.values()) | set(EXTRA))
    pattern = "^(" + "|".join(re.escape(i) for i in ids) + ")$"
    subprocess.run(
        ["cargo", "bench", "-p", "navtwin-core", "--bench", "registration", "--", pattern],
        cwd=ROOT,
        check=True,
    )
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    means = {}
    for meta in (target / "criterion").glob("**/new/benchmark.json"):
        full_id = json.loads(meta.read_text())["full_id"]
        if full_id in ids:
            estimates = json.loads((meta.parent / "estimates.json").read_text())
            # What criterion prints as the time: the slope of its linear sampling if it
            # has one, else the mean.
            est = estimates.get("slope") or estimates["mean"]
            means[full_id] = est["point_estimate"] * 1e-9
    missing = [i for i in ids if i not in means]
    if missing:
        sys.exit(f"criterion left no estimate for {missing}")
    return means


def fmt(seconds):
    """A time per call in ns, us or ms."""
    for unit, scale in (("ns", 1e-9), ("µs", 1e-6), ("ms", 1e-3)):
        if seconds < 1000 * scale:
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds:.3g} s"


def compare():
    """Peers, navtwin's benches, peers again: the ratios of one run."""
    print("## peers, round 1", flush=True)
    first = run_peers()
    print("## navtwin (criterion)", flush=True)
    ours = navtwin_benches()
    print("## peers, round 2", flush=True)
    second = run_peers()
    print("\n| peer | median | best call | navtwin | per call | ratio (median) | ratio (best) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for peer, bench in PAIRS.items():
        med = min(first[peer][0], second[peer][0])
        best = min(first[peer][1], second[peer][1])
        mean = ours[bench]
        print(
            f"| {peer} | {fmt(med)} | {fmt(best)} | `{bench}` | {fmt(mean)} "
            f"| {med / mean:.0f}× | {best / mean:.0f}× |"
        )
    for bench in EXTRA:
        print(f"| – | – | – | `{bench}` | {fmt(ours[bench])} | – | – |")
    load = os.getloadavg()
    print(f"\n(peers: the faster of two rounds; load average {load[0]:.1f} {load[1]:.1f})")


def main():
    if "--compare" in sys.argv[1:]:
        compare()
    else:
        run_peers()


if __name__ == "__main__":
    main()
