"""pytest for the navtwin Python package (issue 20).

Each function is compared with scikit-surgerycore / scikit-surgerycalibration on the same
arrays where those have the function; where they do not (spin, marker check) or where
theirs computes something else (see test_tre_expected_general), against an independent
numpy computation or a known answer. Tolerances: both sides solve the same problem in
float64 with coordinates of ~100 mm, so results agree to rounding (~1e-13 mm); 1e-9 is
that with a wide margin and still a million times below any figure of the lab (0.01 mm).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import navtwin
import sksurgerycalibration.algorithms.pivot as sks_pivot
import sksurgerycore.algorithms.errors as sks_errors
import sksurgerycore.algorithms.procrustes as sks_procrustes

ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-9


def rng(seed: int = 1) -> np.random.Generator:
    return np.random.default_rng(seed)


def point_pair(seed: int = 1, n: int = 36, noise: float = 0.1):
    g = rng(seed)
    moving = g.uniform(-60.0, 60.0, (n, 3))
    r = Rotation.from_rotvec(g.normal(0.0, 0.7, 3)).as_matrix()
    t = g.uniform(-200.0, 200.0, 3)
    fixed = moving @ r.T + t + g.normal(0.0, noise, (n, 3))
    return fixed, moving


def pivot_poses(seed: int = 2, n: int = 40, noise: float = 0.1):
    g = rng(seed)
    tip = np.array([1.0, -3.0, -160.0])
    pivot = np.array([10.0, 20.0, 900.0])
    rots = Rotation.from_rotvec(g.normal(0.0, 0.4, (n, 3))).as_matrix()
    poses = np.zeros((n, 4, 4))
    poses[:, 3, 3] = 1.0
    poses[:, :3, :3] = rots
    poses[:, :3, 3] = pivot - rots @ tip + g.normal(0.0, noise, (n, 3))
    return poses, tip, pivot


# --- register -------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_register_matches_orthogonal_procrustes(seed):
    fixed, moving = point_pair(seed)
    r, t, fre = navtwin.register(fixed, moving)
    r2, t2, fre2 = sks_procrustes.orthogonal_procrustes(fixed, moving)
    assert r.shape == (3, 3) and t.shape == (3,)
    assert r.dtype == np.float64 and t.dtype == np.float64
    np.testing.assert_allclose(r, r2, atol=TOL, rtol=0)
    np.testing.assert_allclose(t, t2.ravel(), atol=TOL, rtol=0)
    assert fre == pytest.approx(fre2, abs=TOL)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


def test_register_residuals_match_compute_fre():
    fixed, moving = point_pair(4)
    r, t, fre = navtwin.register(fixed, moving)
    res = navtwin.register_residuals(fixed, moving)
    assert res.shape == (36,)
    np.testing.assert_allclose(
        res, np.linalg.norm(fixed - (moving @ r.T + t), axis=1), atol=TOL, rtol=0
    )
    assert np.sqrt(np.mean(res**2)) == pytest.approx(fre, abs=1e-12)
    assert sks_errors.compute_fre(fixed, moving, r, t[:, None]) == pytest.approx(
        fre, abs=TOL
    )


def test_register_any_memory_layout_gives_the_same_answer():
    fixed, moving = point_pair(5)
    ref = navtwin.register(fixed, moving)
    big = np.zeros((72, 6))
    big[::2, ::2] = fixed
    layouts = [
        np.asfortranarray(fixed),
        big[::2, ::2],  # strided view
        fixed[::-1][::-1],  # negative strides, twice
        fixed.astype(">f8"),  # the other byte order
        np.frombuffer(b"\0" + fixed.tobytes(), dtype=np.float64, count=108, offset=1).reshape(36, 3),  # unaligned
    ]
    for f in layouts:
        r, t, fre = navtwin.register(f, moving)
        np.testing.assert_array_equal(r, ref[0])
        np.testing.assert_array_equal(t, ref[1])
        assert fre == ref[2]
    # Reversed order of both sets is the same registration.
    r, t, fre = navtwin.register(fixed[::-1], moving[::-1])
    np.testing.assert_allclose(r, ref[0], atol=TOL, rtol=0)
    assert fre == pytest.approx(ref[2], abs=TOL)


def test_outputs_are_fresh_writable_arrays():
    fixed, moving = point_pair(6)
    r1, t1, _ = navtwin.register(fixed, moving)
    r2, _, _ = navtwin.register(fixed, moving)
    assert r1.flags["C_CONTIGUOUS"] and r1.flags["WRITEABLE"] and r1.flags["OWNDATA"]
    r1[0, 0] = 99.0
    t1[:] = 0.0
    assert r2[0, 0] != 99.0


def test_register_analytic_recovers_an_affine_map_and_matches_lstsq():
    g = rng(7)
    moving = g.uniform(-50.0, 50.0, (12, 3))
    a = np.eye(3) + g.normal(0.0, 0.02, (3, 3))
    t = np.array([5.0, -7.0, 30.0])
    exact = navtwin.register_analytic(moving @ a.T + t, moving)
    np.testing.assert_allclose(exact["linear"], a, atol=TOL, rtol=0)
    np.testing.assert_allclose(exact["translation"], t, atol=TOL, rtol=0)
    assert exact["fre"] < 1e-9
    # With noise: the least-squares affine map, as numpy's lstsq gives it.
    fixed = moving @ a.T + t + g.normal(0.0, 0.1, (12, 3))
    fit = navtwin.register_analytic(fixed, moving)
    design = np.hstack([moving, np.ones((12, 1))])
    sol, *_ = np.linalg.lstsq(design, fixed, rcond=None)
    np.testing.assert_allclose(fit["linear"], sol[:3].T, atol=TOL, rtol=0)
    np.testing.assert_allclose(fit["translation"], sol[3], atol=TOL, rtol=0)
    assert fit["determinant"] == pytest.approx(np.linalg.det(sol[:3].T), rel=1e-12)
    np.testing.assert_allclose(
        sorted(fit["scales"], reverse=True), np.linalg.svd(sol[:3].T)[1], atol=TOL, rtol=0
    )


# --- error prediction ------------------------------------------------------------------


def box_layout():
    """Corners of a 100 x 60 x 30 mm box about the origin: principal axes are x, y, z."""
    return np.array(
        [[x, y, z] for x in (-50, 50) for y in (-30, 30) for z in (-15, 15)], dtype=float
    )


@pytest.mark.parametrize("fle", [0.1, 0.25, 1.0])
def test_fre_expected_matches_compute_fre_from_fle(fle):
    fid = rng(8).uniform(-60.0, 60.0, (9, 3))
    expect = np.sqrt(sks_errors.compute_fre_from_fle(fid, fle * fle))
    assert navtwin.fre_expected(fid, fle) == pytest.approx(expect, rel=1e-12)


def test_tre_expected_matches_compute_tre_from_fle_on_a_centred_axis_aligned_layout():
    fid = box_layout()
    targets = np.array([[10.0, 20.0, 80.0], [100.0, -40.0, 5.0], [0.0, 0.0, 0.0]])
    ours = navtwin.tre_expected(fid, targets, 0.25)
    theirs = [sks_errors.compute_tre_from_fle(fid, 0.0625, t[None, :]) for t in targets]
    np.testing.assert_allclose(ours**2, theirs, rtol=1e-12, atol=0)


def fwm_tre_sq(fid, target, fle_sq):
    """FWM 1998 eq. 46, written out: TRE² = FLE²/N (1 + 1/3 Σ d_k²/f_k²)."""
    c = fid.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov(fid.T))

    def dist_sq(p, axis):
        v = p - c
        return float(np.sum((v - np.dot(v, axis) * axis) ** 2))

    s = 0.0
    for k in range(3):
        a = vecs[:, k]
        f_sq = np.mean([dist_sq(q, a) for q in fid])
        s += dist_sq(target, a) / f_sq
    return fle_sq / len(fid) * (1.0 + s / 3.0)


def test_tre_expected_general():
    # scikit-surgerycore 0.8.3's compute_tre_from_fle passes each eigenvector to
    # distance_from_line as a second point of the axis (and takes rows of eig's matrix),
    # so it is FWM's only for a centred layout with axis-aligned principal axes (above).
    # A general layout is checked against FWM eq. 46 written out in numpy.
    g = rng(9)
    fid = g.uniform(-60.0, 60.0, (8, 3)) * [1.0, 0.6, 0.3] + [300.0, -20.0, 50.0]
    targets = g.uniform(-80.0, 80.0, (5, 3))
    ours = navtwin.tre_expected(fid, targets, 0.25)
    assert ours.shape == (5,)
    np.testing.assert_allclose(
        ours**2, [fwm_tre_sq(fid, t, 0.0625) for t in targets], rtol=1e-10, atol=0
    )
    assert navtwin.tre_expected(fid, np.zeros((0, 3)), 0.25).shape == (0,)


# --- pointer calibration ---------------------------------------------------------------


def test_pivot_matches_sksurgerycalibration():
    poses, tip, pivot = pivot_poses()
    ours = navtwin.pivot(poses)
    offset, location, residual = sks_pivot.pivot_calibration(poses)
    np.testing.assert_allclose(ours["tip_in_marker"], offset.ravel(), atol=TOL, rtol=0)
    np.testing.assert_allclose(
        ours["pivot_in_tracker"], location.ravel(), atol=TOL, rtol=0
    )
    # Theirs is the RMS over the 3N components, ours the RMS of the N 3-D distances.
    assert ours["rms"] / np.sqrt(3.0) == pytest.approx(residual, abs=TOL)
    assert ours["n_poses"] == 40 and ours["n_outliers"] == 0
    assert ours["distances"].shape == (40,)
    # Both near the truth (noise 0.1 mm per axis over 40 poses).
    assert np.linalg.norm(ours["tip_in_marker"] - tip) < 0.2


def test_pivot_gates_refuse_with_calibration_refused():
    poses, _, _ = pivot_poses(noise=0.1)
    with pytest.raises(navtwin.CalibrationRefused):
        navtwin.pivot(poses, max_rms=0.01)
    with pytest.raises(navtwin.CalibrationRefused):
        navtwin.pivot(poses, min_spread_deg=170.0)


def spin_poses(axis, n=24, noise_rad=0.0, seed=10):
    """Marker poses K_T_I of a tool turning about `axis` (in I) through 180 degrees."""
    g = rng(seed)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    base = Rotation.from_rotvec([0.3, -0.2, 0.5])
    poses = np.zeros((n, 4, 4))
    poses[:, 3, 3] = 1.0
    for i, ang in enumerate(np.linspace(0.0, np.pi, n)):
        wobble = Rotation.from_rotvec(g.normal(0.0, noise_rad, 3))
        r = base * Rotation.from_rotvec(axis * ang) * wobble
        poses[i, :3, :3] = r.as_matrix()
        poses[i, :3, 3] = [100.0, 50.0, 800.0]
    return poses


def test_spin_recovers_the_shaft_axis():
    # scikit-surgery has no spin calibration: checked against the axis the poses turn about.
    axis = np.array([0.1, -0.2, 0.97])
    out = navtwin.spin(spin_poses(axis))
    a = out["axis_in_marker"]
    np.testing.assert_allclose(np.abs(a @ (axis / np.linalg.norm(axis))), 1.0, atol=1e-12)
    assert out["rms"] < 1e-9 and out["n_rotations"] == 23
    assert out["spread_deg"] == pytest.approx(180.0, abs=1e-6)
    noisy = navtwin.spin(spin_poses(axis, noise_rad=0.002))
    assert np.degrees(np.arccos(abs(noisy["axis_in_marker"] @ (axis / np.linalg.norm(axis))))) < 1.0
    with pytest.raises(navtwin.CalibrationRefused):
        navtwin.spin(spin_poses(axis, noise_rad=0.002), max_residual=1e-6)


# --- markers ---------------------------------------------------------------------------


def test_marker_design_then_check():
    markers = navtwin.marker_design(count=3, seed=1)
    assert len(markers) == 3 and all(m.shape == (4, 3) for m in markers)
    out = navtwin.marker_check(markers)
    assert out["valid"]
    assert all(m["valid"] and not m["violations"] for m in out["markers"])
    assert [(p["a"], p["b"]) for p in out["pairs"]] == [(0, 1), (0, 2), (1, 2)]
    for m, rep in zip(markers, out["markers"]):
        for i, j, length in rep["segments"]:
            assert length == pytest.approx(np.linalg.norm(m[i] - m[j]), abs=1e-12)


def test_marker_check_finds_broken_rules():
    small = np.array([[0, 0, 0], [20, 0, 0], [0, 30, 0], [0, 0, 40]], dtype=float)
    out = navtwin.marker_check([small])
    assert not out["valid"] and out["markers"][0]["violations"]
    m = navtwin.marker_design(count=1, seed=2)[0]
    twin = navtwin.marker_check([m, m + 10.0])
    assert not twin["pairs"][0]["distinguishable"] and not twin["valid"]


# --- bad input -------------------------------------------------------------------------

GOOD = point_pair(11)[0]


@pytest.mark.parametrize(
    "bad, exc",
    [
        (GOOD.tolist(), TypeError),
        (GOOD.astype(np.float32), TypeError),
        (GOOD.astype(np.int64), TypeError),
        (GOOD.astype(np.complex128), TypeError),
        ("not an array", TypeError),
        (None, TypeError),
        (GOOD[:, :2], ValueError),
        (GOOD.ravel(), ValueError),
        (GOOD.reshape(1, 36, 3), ValueError),
        (np.float64(3.0), TypeError),  # a numpy scalar is not an array
        (np.array(3.0), ValueError),  # 0-d
        (np.where(np.arange(108).reshape(36, 3) == 7, np.nan, GOOD), ValueError),
        (np.where(np.arange(108).reshape(36, 3) == 9, -np.inf, GOOD), ValueError),
        (GOOD[:35], ValueError),  # count mismatch
        (np.zeros((36, 3)), ValueError),  # degenerate: all points coincide
    ],
)
def test_register_bad_input(bad, exc):
    with pytest.raises(exc):
        navtwin.register(bad, GOOD)
    with pytest.raises(exc):
        navtwin.register(GOOD, bad)


def test_error_messages_name_the_argument_and_the_problem():
    with pytest.raises(ValueError, match=r"moving: expected shape \(N, 3\), got \(36, 2\)"):
        navtwin.register(GOOD, GOOD[:, :2])
    with pytest.raises(TypeError, match="fixed: expected a numpy float64 array, got list"):
        navtwin.register([[0.0, 0.0, 0.0]], GOOD)
    with pytest.raises(navtwin.NavtwinError, match="point counts differ"):
        navtwin.register(GOOD, GOOD[:10])
    assert issubclass(navtwin.NavtwinError, ValueError)
    assert issubclass(navtwin.CalibrationRefused, navtwin.NavtwinError)


def test_too_few_points():
    with pytest.raises(ValueError):
        navtwin.register(GOOD[:2], GOOD[:2])
    with pytest.raises(ValueError):
        navtwin.register_analytic(GOOD[:3], GOOD[:3])
    with pytest.raises(ValueError):
        navtwin.register(np.zeros((0, 3)), np.zeros((0, 3)))


def test_prediction_bad_input():
    fid = box_layout()
    for fle in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            navtwin.tre_expected(fid, fid, fle)
        with pytest.raises(ValueError):
            navtwin.fre_expected(fid, fle)
    with pytest.raises(TypeError):
        navtwin.fre_expected(fid, "0.1")
    with pytest.raises(ValueError):
        navtwin.tre_expected(fid[:2], fid, 0.1)
    with pytest.raises(ValueError):
        navtwin.tre_expected(fid, np.array([[np.nan, 0.0, 0.0]]), 0.1)


def test_pose_bad_input():
    poses, _, _ = pivot_poses()
    with pytest.raises(ValueError, match=r"expected shape \(N, 4, 4\)"):
        navtwin.pivot(poses[:, :3, :])
    with pytest.raises(TypeError):
        navtwin.pivot(poses.astype(np.float32))
    sheared = poses.copy()
    sheared[3, 0, 1] += 0.1
    with pytest.raises(ValueError, match=r"poses\[3\]: not a rigid transform"):
        navtwin.pivot(sheared)
    last = poses.copy()
    last[5, 3, 0] = 1.0
    with pytest.raises(ValueError, match=r"poses\[5\]"):
        navtwin.spin(last)
    nan = poses.copy()
    nan[0, 0, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        navtwin.pivot(nan)
    with pytest.raises(ValueError):
        navtwin.pivot(poses[:3])
    with pytest.raises(ValueError):
        navtwin.spin(np.zeros((0, 4, 4)))


def test_marker_bad_input():
    m = navtwin.marker_design(count=1, seed=3)[0]
    with pytest.raises(TypeError):
        navtwin.marker_check(m)  # one array, not a list of them
    with pytest.raises(TypeError):
        navtwin.marker_check(5)
    with pytest.raises(ValueError):
        navtwin.marker_check([])
    with pytest.raises(ValueError):
        navtwin.marker_check([m[:, :2]])
    three = navtwin.marker_check([m[:3]])  # three spheres for four-sphere rules
    assert not three["valid"] and three["markers"][0]["violations"]
    with pytest.raises(ValueError):
        navtwin.marker_design(count=2, seed=1, extent=(float("nan"), 1.0, 1.0))
    with pytest.raises(ValueError):
        navtwin.marker_design(count=2, seed=1, extent=(1.0, 1.0, 1.0), max_attempts=50)
    with pytest.raises(OverflowError):
        navtwin.marker_design(count=-1)


# --- scenario runs ---------------------------------------------------------------------


def navtwin_cli() -> Path:
    exe = Path(os.environ.get("NAVTWIN_BIN", ROOT / "target" / "release" / "navtwin"))
    if not exe.is_file():
        pytest.skip(f"no navtwin CLI at {exe} (build it: cargo build --release)")
    return exe


def test_run_equals_the_cli_summary_json(tmp_path):
    scenario = ROOT / "scenarios" / "fixed_mockup.toml"
    out = tmp_path / "cli"
    subprocess.run(
        [str(navtwin_cli()), "run", str(scenario), "--out", str(out), "--seed", "7",
         "--trials", "3", "--size", "ci"],
        check=True, capture_output=True, cwd=ROOT,
    )
    res = navtwin.run(scenario, seed=7, trials=3, size="ci")
    summary = json.loads((out / "summary.json").read_text())
    assert res.summary == summary["figures"]  # exact: shortest round-trip numbers
    assert set(res.figures) == {f["key"] for f in summary["figures"]}
    assert res.meta == {"scenario": "fixed_mockup", "seed": 7, "trials": 3, "size": "ci"}
    with open(out / "trials.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["trial", "seed", *res.metrics]
    table = res.trials_array
    assert table.dtype.names == ("trial", "seed", *res.metrics)
    assert len(table) == 3
    for row, rec in zip(rows[1:], table):
        assert int(row[0]) == rec["trial"] and int(row[1]) == rec["seed"]
        assert [float(x) for x in row[2:]] == [float(rec[m]) for m in res.metrics]
    assert "Result 'fixed_mockup'" in repr(res)


def test_run_writes_the_run_directory_when_asked(tmp_path):
    res = navtwin.run(ROOT / "scenarios" / "fixed_mockup.toml", size="ci", out=tmp_path)
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["figures"] == res.summary


def test_run_trials_is_a_dataframe_with_pandas_else_the_structured_array():
    res = navtwin.run(str(ROOT / "scenarios" / "fixed_mockup.toml"), size="ci")
    try:
        import pandas  # noqa: F401
    except ImportError:
        assert res.trials is res.trials_array
    else:
        assert list(res.trials.columns) == ["trial", "seed", *res.metrics]


def longest_stall(fn):
    """Runs fn in a thread while this one ticks; the longest stretch of fn's call with no tick."""
    window = {}
    done = threading.Event()

    def work():
        window["start"] = time.perf_counter()
        fn()
        window["end"] = time.perf_counter()
        done.set()

    ticks = []
    th = threading.Thread(target=work)
    th.start()
    while not done.is_set():
        ticks.append(time.perf_counter())
    th.join()
    a, b = window["start"], window["end"]
    inside = [a] + [t for t in ticks if a < t < b] + [b]
    return max(y - x for x, y in zip(inside, inside[1:])), b - a


def test_run_releases_the_gil():
    scenario = ROOT / "scenarios" / "fixed_mockup.toml"
    stall, length = longest_stall(lambda: navtwin.run(scenario, trials=24, size="ci"))
    # With the GIL held for the native run this thread could not tick at all during the
    # call (stall ≈ length: 93-97 % measured for register on 2e6 points, which holds it);
    # released, it ticks throughout (longest stall measured 0.11 s of a 1.6 s run on the
    # shared 2-core machine, rayon on both cores). Half the call lies between the two.
    assert length > 0.2, "the run is too short to tell"
    assert stall < 0.5 * length, (stall, length)


def test_register_holds_the_gil_so_the_stall_check_can_fail():
    # The check above is able to fail: a call that keeps the GIL stalls this thread for
    # nearly all of it (93-97 % measured; the rest is the handover before the call).
    p = rng(12).uniform(-50.0, 50.0, (2_000_000, 3))
    q = p + 1.0
    stall, length = longest_stall(lambda: navtwin.register(p, q))
    assert stall > 0.75 * length


@pytest.mark.parametrize(
    "kwargs, exc",
    [
        ({"size": "huge"}, ValueError),
        ({"size": 1}, TypeError),
        ({"trials": 0}, ValueError),
        ({"trials": "2"}, TypeError),
        ({"trials": True}, TypeError),
        ({"trials": 1.5}, TypeError),
        ({"seed": -1}, ValueError),
        ({"seed": 2**64}, ValueError),
        ({"seed": "7"}, TypeError),
    ],
)
def test_run_bad_arguments(kwargs, exc):
    with pytest.raises(exc):
        navtwin.run(ROOT / "scenarios" / "fixed_mockup.toml", **kwargs)


def test_run_bad_scenarios(tmp_path):
    with pytest.raises(OSError):
        navtwin.run(tmp_path / "missing.toml")
    with pytest.raises(TypeError):
        navtwin.run(42)
    bad = tmp_path / "bad.toml"
    bad.write_text("this is = not [ toml")
    with pytest.raises(navtwin.NavtwinError):
        navtwin.run(bad)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('name = "x"\nseed = 1\n[study]\nkind = "no_such_study"\n')
    with pytest.raises(navtwin.NavtwinError):
        navtwin.run(unknown)


def test_docstrings_and_stubs():
    for name in navtwin.__all__:
        assert getattr(navtwin, name).__doc__, name
    stub = Path(navtwin.__file__).with_name("_native.pyi")
    text = stub.read_text()
    for name in ("register", "register_analytic", "fre_expected", "tre_expected", "pivot",
                 "spin", "marker_check", "marker_design", "run_scenario_raw"):
        assert f"def {name}(" in text, name
    assert "class Lab:" in text and "class NavtwinError(ValueError)" in text


# --- the simulated lab, frame by frame -------------------------------------------------


def test_lab_frames():
    lab = navtwin.Lab(str(ROOT / "scenarios" / "params.toml"), seed=1)
    first = lab.frame()
    assert first["rigid_bodies"], "the session tracker defines the pointer and Mi"
    f = lab.frame(0.5)
    assert f["timestamp_s"] >= 0.5 - 1e-9 and f["frame_number"] > first["frame_number"]
    for name, b in f["rigid_bodies"].items():
        pose = b["pose"]
        assert pose.shape == (4, 4) and pose.dtype == np.float64
        np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
        np.testing.assert_array_equal(pose[3], [0.0, 0.0, 0.0, 1.0])
        assert b["markers"].ndim == 2 and b["markers"].shape[1] == 3
        if b["tracking_valid"]:
            # The reconstructed spheres sit on the body: within its mean fit error
            # (tenths of a millimetre) of where the pose puts its centroid.
            assert b["mean_error_mm"] < 1.0
    assert f["unlabelled"].shape[1] == 3
    assert lab.next_time > f["timestamp_s"]
    # Same seed, same frames.
    again = navtwin.Lab(str(ROOT / "scenarios" / "params.toml"), seed=1)
    again.frame()
    g = again.frame(0.5)
    for name, b in f["rigid_bodies"].items():
        np.testing.assert_array_equal(g["rigid_bodies"][name]["pose"], b["pose"])


def test_lab_bad_input(tmp_path):
    with pytest.raises(OSError):
        navtwin.Lab(str(tmp_path / "missing.toml"))
    with pytest.raises(ValueError):
        navtwin.Lab(str(ROOT / "scenarios" / "params.toml"), calibration="bent")
    lab = navtwin.Lab(str(ROOT / "scenarios" / "params.toml"))
    with pytest.raises(ValueError):
        lab.frame(float("nan"))
    with pytest.raises(ValueError):
        lab.frame(1e9)
    with pytest.raises(TypeError):
        lab.frame("soon")


def test_lab_from_another_thread():
    lab = navtwin.Lab(str(ROOT / "scenarios" / "params.toml"), seed=2)
    got = []
    th = threading.Thread(target=lambda: got.append(lab.frame(0.2)))
    th.start()
    th.join()
    assert got and got[0]["timestamp_s"] >= 0.2 - 1e-9
    assert lab.frame()["frame_number"] == got[0]["frame_number"] + 1
