//! `navtwin._native`: the Python extension of the `navtwin` package (issue 20).
//!
//! The same navtwin-core functions the CLI's verbs call (`src/verbs/*.rs`), and the
//! scenario runner of navtwin-scenarios, with numpy float64 arrays in and out. Every input
//! is checked here before it reaches the core: a wrong type is a `TypeError`, a wrong shape
//! or a non-finite value a `ValueError`, a refusal of the core a `navtwin.NavtwinError`
//! (a `ValueError`). Nothing panics on bad input. The Python layer (`navtwin/__init__.py`)
//! adds the `Result` class of `run` and the docstrings users see.

use nalgebra::{Matrix3, Matrix4, Point3, Vector3};
use navtwin_core::marker_design::{DesignSearch, MarkerDesignRules};
use navtwin_core::seeded::SeededRng;
use navtwin_core::{
    CoreError, PivotSettings, Pose, SpinSettings, calibrate_pivot, calibrate_spin, fit_affine,
    predict, register as core_register,
};
use navtwin_lab::LabError;
use navtwin_lab::calibrated_tracker::CalibrationState;
use navtwin_lab::scenes::ToolScene;
use navtwin_lab::world::{SimLab, SimLabConfig};
use navtwin_scenarios::{RunOptions, ScenarioError as RsScenarioError, Size, run_scenario};
use navtwin_sim::tracker::SimTracker;
use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rand::SeedableRng;
use std::path::PathBuf;
use std::sync::Mutex;

mod array;

create_exception!(
    _native,
    NavtwinError,
    PyValueError,
    "A computation the navtwin core or a scenario refused (a ValueError)."
);
create_exception!(
    _native,
    CalibrationRefused,
    NavtwinError,
    "A calibration refused by its quality gates (too few poses, too little spread, a \
     residual over its limit)."
);

/// A core error as the Python exception that names it.
fn core_err(what: &str, e: CoreError) -> PyErr {
    let msg = format!("{what}: {e}");
    match e {
        CoreError::Refused(_) => CalibrationRefused::new_err(msg),
        _ => NavtwinError::new_err(msg),
    }
}

/// A scenario error: a file that cannot be read is an `OSError`, the rest `NavtwinError`.
fn scenario_err(e: RsScenarioError) -> PyErr {
    match &e {
        RsScenarioError::Lab(LabError::Io { .. }) => PyOSError::new_err(e.to_string()),
        _ => NavtwinError::new_err(e.to_string()),
    }
}

/// Fails with a `ValueError` naming the first non-finite entry.
fn finite<'a>(what: &str, values: impl IntoIterator<Item = &'a f64>) -> PyResult<()> {
    match values.into_iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PyValueError::new_err(format!(
            "{what}: non-finite value (NaN or infinity) at flat index {i}"
        ))),
    }
}

/// An (N, 3) float64 array as points.
fn points(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<Point3<f64>>> {
    let a = array::read(obj, what)?;
    if a.shape.len() != 2 || a.shape[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "{what}: expected shape (N, 3), got {}",
            shape_str(&a.shape)
        )));
    }
    finite(what, a.values.iter())?;
    Ok(a.values
        .chunks_exact(3)
        .map(|c| Point3::new(c[0], c[1], c[2]))
        .collect())
}

/// An (N, 4, 4) float64 array of homogeneous rigid transforms as poses.
fn poses(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<Pose>> {
    let a = array::read(obj, what)?;
    if a.shape.len() != 3 || a.shape[1] != 4 || a.shape[2] != 4 {
        return Err(PyValueError::new_err(format!(
            "{what}: expected shape (N, 4, 4), got {}",
            shape_str(&a.shape)
        )));
    }
    finite(what, a.values.iter())?;
    a.values
        .chunks_exact(16)
        .enumerate()
        .map(|(k, v)| {
            let m = Matrix4::from_fn(|r, c| v[4 * r + c]);
            Pose::from_matrix4(&m).map_err(|e| PyValueError::new_err(format!("{what}[{k}]: {e}")))
        })
        .collect()
}

/// A finite float argument.
fn finite_arg(what: &str, x: f64) -> PyResult<f64> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(PyValueError::new_err(format!(
            "{what}: must be finite, got {x}"
        )))
    }
}

/// A shape as numpy prints it: `(3,)`, `(2, 4)`.
fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A (3, 3) float64 array.
fn mat3<'py>(py: Python<'py>, m: &Matrix3<f64>) -> PyResult<Bound<'py, PyAny>> {
    let v: Vec<f64> = (0..9).map(|k| m[(k / 3, k % 3)]).collect();
    array::new(py, &[3, 3], &v)
}

/// A (3,) float64 array.
fn vec3<'py>(py: Python<'py>, v: &Vector3<f64>) -> PyResult<Bound<'py, PyAny>> {
    array::new(py, &[3], v.as_slice())
}

/// A (n,) float64 array.
fn vec_f64<'py>(py: Python<'py>, v: &[f64]) -> PyResult<Bound<'py, PyAny>> {
    array::new(py, &[v.len()], v)
}

/// Rigid paired-point registration (Arun/Horn SVD, reflection-guarded): fixed ≈ R·moving + t.
/// Returns (R (3, 3), t (3,), FRE RMS in the points' unit).
#[pyfunction]
fn register<'py>(
    py: Python<'py>,
    fixed: &Bound<'py, PyAny>,
    moving: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, f64)> {
    let f = points(fixed, "fixed")?;
    let m = points(moving, "moving")?;
    let r = core_register(&f, &m).map_err(|e| core_err("register", e))?;
    Ok((
        mat3(py, &r.fixed_t_moving.rotation_matrix())?,
        vec3(py, &r.fixed_t_moving.translation())?,
        r.fre_rms,
    ))
}

/// The residuals of [`register`]: per point ‖fixed − (R·moving + t)‖, in input order.
#[pyfunction]
fn register_residuals<'py>(
    py: Python<'py>,
    fixed: &Bound<'py, PyAny>,
    moving: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let f = points(fixed, "fixed")?;
    let m = points(moving, "moving")?;
    let r = core_register(&f, &m).map_err(|e| core_err("register", e))?;
    vec_f64(py, &r.residuals)
}

/// The analytic affine solve fixed ≈ A·moving + t (12 unknowns, ≥ 4 non-coplanar points),
/// with its distortion, as `navtwin register --method analytic --json` reports it.
#[pyfunction]
fn register_analytic<'py>(
    py: Python<'py>,
    fixed: &Bound<'py, PyAny>,
    moving: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let f = points(fixed, "fixed")?;
    let m = points(moving, "moving")?;
    let a = fit_affine(&f, &m).map_err(|e| core_err("register_analytic", e))?;
    let d = PyDict::new(py);
    d.set_item("linear", mat3(py, &a.linear)?)?;
    d.set_item("translation", vec3(py, &a.translation)?)?;
    d.set_item("fre", a.fre_rms)?;
    d.set_item("residuals", vec_f64(py, &a.residuals)?)?;
    d.set_item("determinant", a.distortion.determinant)?;
    d.set_item("scales", vec_f64(py, &a.distortion.scales)?)?;
    d.set_item("shear_deg", a.distortion.shear_rad.to_degrees())?;
    d.set_item("orthogonality_error", a.distortion.orthogonality_error)?;
    d.set_item("orthogonal_part", mat3(py, &a.distortion.orthogonal_part)?)?;
    Ok(d)
}

/// Expected RMS FRE (Fitzpatrick, West, Maurer 1998) for isotropic FLE of RMS `fle_rms`
/// (the 3-D FLE vector's, √E‖FLE‖²).
#[pyfunction]
fn fre_expected(fiducials: &Bound<'_, PyAny>, fle_rms: f64) -> PyResult<f64> {
    let f = points(fiducials, "fiducials")?;
    let p = predict(&f, finite_arg("fle_rms", fle_rms)?, &[])
        .map_err(|e| core_err("fre_expected", e))?;
    Ok(p.fre_rms)
}

/// Expected RMS TRE (FWM 1998) at each target, in input order.
#[pyfunction]
fn tre_expected<'py>(
    py: Python<'py>,
    fiducials: &Bound<'py, PyAny>,
    targets: &Bound<'py, PyAny>,
    fle_rms: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let f = points(fiducials, "fiducials")?;
    let t = points(targets, "targets")?;
    let p = predict(&f, finite_arg("fle_rms", fle_rms)?, &t)
        .map_err(|e| core_err("tre_expected", e))?;
    vec_f64(py, &p.tre_rms)
}

/// Pivot calibration (the CLI's `navtwin pivot`) from marker poses K_T_I (N, 4, 4).
#[pyfunction]
#[pyo3(signature = (poses_k_t_i, max_rms=None, min_spread_deg=None))]
fn pivot<'py>(
    py: Python<'py>,
    poses_k_t_i: &Bound<'py, PyAny>,
    max_rms: Option<f64>,
    min_spread_deg: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let p = poses(poses_k_t_i, "poses")?;
    let mut settings = PivotSettings::default();
    if let Some(x) = max_rms {
        settings.max_rms_mm = finite_arg("max_rms", x)?;
    }
    if let Some(x) = min_spread_deg {
        settings.min_spread_rad = finite_arg("min_spread_deg", x)?.to_radians();
    }
    let c = calibrate_pivot(&p, &settings).map_err(|e| core_err("pivot", e))?;
    let d = PyDict::new(py);
    d.set_item("tip_in_marker", vec3(py, &c.tip_in_marker)?)?;
    d.set_item("pivot_in_tracker", vec3(py, &c.pivot_in_tracker.coords)?)?;
    d.set_item("rms", c.rms_distance)?;
    d.set_item("mean_distance", c.mean_distance)?;
    d.set_item("distances", vec_f64(py, &c.distances)?)?;
    d.set_item("n_poses", p.len())?;
    d.set_item("n_outliers", c.outliers.len())?;
    d.set_item("outliers", c.outliers.clone())?;
    d.set_item("spread_deg", c.spread_rad.to_degrees())?;
    Ok(d)
}

/// Spin calibration (the CLI's `navtwin spin`): the shaft axis in the marker frame.
#[pyfunction]
#[pyo3(signature = (poses_k_t_i, max_residual=None))]
fn spin<'py>(
    py: Python<'py>,
    poses_k_t_i: &Bound<'py, PyAny>,
    max_residual: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let p = poses(poses_k_t_i, "poses")?;
    let mut settings = SpinSettings::default();
    if let Some(x) = max_residual {
        settings.max_residual = finite_arg("max_residual", x)?;
    }
    let c = calibrate_spin(&p, &settings).map_err(|e| core_err("spin", e))?;
    let d = PyDict::new(py);
    d.set_item("axis_in_marker", vec3(py, &c.axis_in_marker.into_inner())?)?;
    d.set_item("rms", c.residual)?;
    d.set_item("n_rotations", c.n_rotations)?;
    d.set_item("spread_deg", c.spread_rad.to_degrees())?;
    Ok(d)
}

/// The design rules from keyword arguments (defaults of docs/lab.md, thesis Table 6.3).
fn rules(
    spheres: usize,
    d_min: f64,
    d_max: f64,
    delta_d_min: f64,
    delta_alpha_min_deg: f64,
) -> PyResult<MarkerDesignRules> {
    Ok(MarkerDesignRules {
        spheres,
        d_min: finite_arg("d_min", d_min)?,
        d_max: finite_arg("d_max", d_max)?,
        delta_d_min: finite_arg("delta_d_min", delta_d_min)?,
        delta_alpha_min_rad: finite_arg("delta_alpha_min_deg", delta_alpha_min_deg)?.to_radians(),
    })
}

/// Marker check (the CLI's `navtwin marker check`): each marker against the rules, every
/// pair for distinguishability. `markers` is a sequence of (n, 3) arrays.
#[pyfunction]
#[pyo3(signature = (markers, *, spheres=4, d_min=50.0, d_max=100.0, delta_d_min=5.0, delta_alpha_min_deg=2.0))]
fn marker_check<'py>(
    py: Python<'py>,
    markers: &Bound<'py, PyAny>,
    spheres: usize,
    d_min: f64,
    d_max: f64,
    delta_d_min: f64,
    delta_alpha_min_deg: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let rules = rules(spheres, d_min, d_max, delta_d_min, delta_alpha_min_deg)?;
    if markers.hasattr("dtype")? || markers.is_instance_of::<pyo3::types::PyString>() {
        return Err(PyTypeError::new_err(
            "markers: expected a sequence of (n, 3) float64 arrays (a list), not one array",
        ));
    }
    let items: Vec<Bound<'py, PyAny>> = markers
        .try_iter()
        .map_err(|_| {
            PyTypeError::new_err(format!(
                "markers: expected a sequence of (n, 3) float64 arrays, got {}",
                array::describe(markers)
            ))
        })?
        .collect::<PyResult<_>>()?;
    if items.is_empty() {
        return Err(PyValueError::new_err("markers: need at least one marker"));
    }
    let sets = items
        .iter()
        .enumerate()
        .map(|(k, m)| points(m, &format!("markers[{k}]")))
        .collect::<PyResult<Vec<_>>>()?;
    let reports = PyList::empty(py);
    let mut all_valid = true;
    for (k, m) in sets.iter().enumerate() {
        let r = rules
            .check_marker(m)
            .map_err(|e| core_err(&format!("markers[{k}]"), e))?;
        all_valid &= r.is_valid();
        let d = PyDict::new(py);
        d.set_item("valid", r.is_valid())?;
        let seg: Vec<(usize, usize, f64)> =
            r.segments.iter().map(|s| (s.i, s.j, s.length)).collect();
        d.set_item("segments", seg)?;
        d.set_item("min_length_difference", r.min_length_difference)?;
        d.set_item("violations", r.violations.clone())?;
        reports.append(d)?;
    }
    let pairs = PyList::empty(py);
    for i in 0..sets.len() {
        for j in i + 1..sets.len() {
            let p = rules
                .check_pair(&sets[i], &sets[j])
                .map_err(|e| core_err(&format!("markers[{i}] and markers[{j}]"), e))?;
            all_valid &= p.distinguishable();
            let d = PyDict::new(py);
            d.set_item("a", i)?;
            d.set_item("b", j)?;
            d.set_item("distinguishable", p.distinguishable())?;
            let min = p.min_angle_difference_rad;
            d.set_item(
                "min_angle_difference_deg",
                min.is_finite().then(|| min.to_degrees()),
            )?;
            d.set_item("confusable", p.confusable.clone())?;
            pairs.append(d)?;
        }
    }
    let out = PyDict::new(py);
    out.set_item("markers", reports)?;
    out.set_item("pairs", pairs)?;
    out.set_item("valid", all_valid)?;
    Ok(out)
}

/// Marker design (the CLI's `navtwin marker design`): `count` mutually distinguishable
/// markers by seeded random search; each an (n, 3) array of sphere centres about their
/// centroid (mm). Releases the GIL while it searches.
#[pyfunction]
#[pyo3(signature = (count=4, seed=1, extent=(100.0, 100.0, 30.0), max_attempts=200_000, *, spheres=4, d_min=50.0, d_max=100.0, delta_d_min=5.0, delta_alpha_min_deg=2.0))]
#[allow(clippy::too_many_arguments)]
fn marker_design<'py>(
    py: Python<'py>,
    count: usize,
    seed: u64,
    extent: (f64, f64, f64),
    max_attempts: usize,
    spheres: usize,
    d_min: f64,
    d_max: f64,
    delta_d_min: f64,
    delta_alpha_min_deg: f64,
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let rules = rules(spheres, d_min, d_max, delta_d_min, delta_alpha_min_deg)?;
    let e = Vector3::new(
        finite_arg("extent", extent.0)?,
        finite_arg("extent", extent.1)?,
        finite_arg("extent", extent.2)?,
    );
    let search = DesignSearch {
        count,
        extent_mm: e,
        max_attempts,
    };
    let markers = py
        .detach(|| rules.design(&search, &mut SeededRng::seed_from_u64(seed)))
        .map_err(|e| core_err("marker_design", e))?;
    markers
        .iter()
        .map(|m| {
            let v: Vec<f64> = m.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
            array::new(py, &[m.len(), 3], &v)
        })
        .collect()
}

/// Runs a scenario file (`navtwin run`), releasing the GIL while the trials run. Returns the
/// raw pieces the Python `navtwin.Result` is built from.
#[pyfunction]
#[pyo3(signature = (scenario, seed, trials, size, out))]
fn run_scenario_raw<'py>(
    py: Python<'py>,
    scenario: PathBuf,
    seed: Option<u64>,
    trials: usize,
    size: &str,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let size = match size {
        "full" => Size::Full,
        "ci" => Size::Ci,
        other => {
            return Err(PyValueError::new_err(format!(
                "size: expected \"full\" or \"ci\", got {other:?}"
            )));
        }
    };
    if trials == 0 {
        return Err(PyValueError::new_err("trials: must be at least 1"));
    }
    let opts = RunOptions {
        out,
        seed,
        trials,
        shard: None,
        size,
        progress: false,
    };
    let report = py
        .detach(|| run_scenario(&scenario, &opts))
        .map_err(scenario_err)?;
    let figures = serde_json::to_string(&report.figures)
        .map_err(|e| NavtwinError::new_err(format!("figures: {e}")))?;
    let t = &report.trials;
    let n = t.records.len();
    let m = t.names.len();
    let mut values = vec![f64::NAN; n * m];
    for (r, rec) in t.records.iter().enumerate() {
        for (c, v) in rec.values.iter().enumerate().take(m) {
            values[r * m + c] = *v;
        }
    }
    let index: Vec<usize> = t.records.iter().map(|r| r.index).collect();
    let seeds: Vec<u64> = t.records.iter().map(|r| r.seed).collect();
    let meta = PyDict::new(py);
    meta.set_item("scenario", &report.meta.scenario)?;
    meta.set_item("seed", report.meta.seed)?;
    meta.set_item("trials", report.meta.trials)?;
    meta.set_item("size", &report.meta.size)?;
    let d = PyDict::new(py);
    d.set_item("meta", meta)?;
    d.set_item("figures_json", figures)?;
    d.set_item("names", t.names.clone())?;
    d.set_item("trial", index)?;
    d.set_item("seed", seeds)?;
    d.set_item("values", array::new(py, &[n, m], &values)?)?;
    d.set_item("notes", report.notes.clone())?;
    Ok(d)
}

/// The simulated lab, frame by frame: the wand-calibrated tracker filming the pointer
/// resting on fiducial 0 and the mock-up's marker Mi (navtwin-lab's `SimLab` and its
/// session tracker), for procedures written in Python.
#[pyclass(module = "navtwin")]
struct Lab {
    tracker: Mutex<SimTracker<ToolScene>>,
    seed: u64,
}

#[pymethods]
impl Lab {
    /// Builds the world from a parameter file (`scenarios/params.toml`) and a seed;
    /// `calibration` is "wand" (as the lab), "wand_then_bumped" or "perfect".
    #[new]
    #[pyo3(signature = (params, seed=1, calibration="wand"))]
    fn new(py: Python<'_>, params: PathBuf, seed: u64, calibration: &str) -> PyResult<Self> {
        let calibration_state = match calibration {
            "wand" => CalibrationState::Wand,
            "wand_then_bumped" => CalibrationState::WandThenBumped,
            "perfect" => CalibrationState::Perfect,
            other => {
                return Err(PyValueError::new_err(format!(
                    "calibration: expected \"wand\", \"wand_then_bumped\" or \"perfect\", got {other:?}"
                )));
            }
        };
        let cfg = SimLabConfig {
            params,
            seed,
            calibration_state,
            pace: false,
            ..SimLabConfig::default()
        };
        let tracker = py
            .detach(|| SimLab::new(&cfg).and_then(|lab| lab.tracker()))
            .map_err(|e| scenario_err(RsScenarioError::Lab(e)))?;
        Ok(Self {
            tracker: Mutex::new(tracker),
            seed,
        })
    }

    /// The seed the world was built with.
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }

    /// The exposure time of the next frame (s).
    #[getter]
    fn next_time(&self) -> f64 {
        self.lock().next_exposure_s()
    }

    /// The first frame exposed at or after `t` (s; frames in between are taken and
    /// dropped, as a client that does not read them); without `t`, the next frame. A dict:
    /// frame_number, timestamp_s, latency_ms, rigid_bodies ({name: {id, pose (4, 4)
    /// K_T_body, markers (n, 3), mean_error_mm, tracking_valid}}), unlabelled (m, 3), mm.
    #[pyo3(signature = (t=None))]
    fn frame<'py>(&self, py: Python<'py>, t: Option<f64>) -> PyResult<Bound<'py, PyDict>> {
        let t = t.map(|t| finite_arg("t", t)).transpose()?;
        // The frames are computed with the GIL released; the lock keeps two Python
        // threads from stepping one tracker at once.
        let f = py
            .detach(|| {
                let mut tracker = self.lock();
                if let Some(t) = t {
                    let next = tracker.next_exposure_s();
                    if t - next > 3600.0 {
                        return Err(format!(
                            "t: {t} s is more than an hour after the next frame ({next} s)"
                        ));
                    }
                    while tracker.next_exposure_s() < t - 1e-9 {
                        tracker.frame().map_err(|e| format!("tracker: {e}"))?;
                    }
                }
                tracker.frame().map_err(|e| format!("tracker: {e}"))
            })
            .map_err(|m| {
                if m.starts_with("t: ") {
                    PyValueError::new_err(m)
                } else {
                    NavtwinError::new_err(m)
                }
            })?;
        let bodies = PyDict::new(py);
        for b in &f.rigid_bodies {
            let d = PyDict::new(py);
            d.set_item("id", b.id)?;
            let m = b.pose.to_matrix4();
            let v: Vec<f64> = (0..16).map(|k| m[(k / 4, k % 4)]).collect();
            d.set_item("pose", array::new(py, &[4, 4], &v)?)?;
            d.set_item("markers", points_array(py, &b.markers)?)?;
            d.set_item("mean_error_mm", b.mean_error_mm)?;
            d.set_item("tracking_valid", b.tracking_valid)?;
            bodies.set_item(&b.name, d)?;
        }
        let out = PyDict::new(py);
        out.set_item("frame_number", f.frame_number)?;
        out.set_item("timestamp_s", f.timestamp_s)?;
        out.set_item("latency_ms", f.latency_ms)?;
        out.set_item("rigid_bodies", bodies)?;
        out.set_item("unlabelled", points_array(py, &f.unlabelled)?)?;
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "<navtwin.Lab seed {}, next frame at {:.4} s>",
            self.seed,
            self.lock().next_exposure_s()
        )
    }
}

impl Lab {
    /// The tracker (a panic while it was held leaves no broken invariant: the next frame
    /// starts from the tracker's state as it is).
    fn lock(&self) -> std::sync::MutexGuard<'_, SimTracker<ToolScene>> {
        navtwin_core::sync::lock(&self.tracker)
    }
}

/// An (n, 3) float64 array of points.
fn points_array<'py>(py: Python<'py>, p: &[Point3<f64>]) -> PyResult<Bound<'py, PyAny>> {
    let v: Vec<f64> = p.iter().flat_map(|q| [q.x, q.y, q.z]).collect();
    array::new(py, &[p.len(), 3], &v)
}

/// The extension module `navtwin._native`.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("NavtwinError", py.get_type::<NavtwinError>())?;
    m.add("CalibrationRefused", py.get_type::<CalibrationRefused>())?;
    m.add_function(wrap_pyfunction!(register, m)?)?;
    m.add_function(wrap_pyfunction!(register_residuals, m)?)?;
    m.add_function(wrap_pyfunction!(register_analytic, m)?)?;
    m.add_function(wrap_pyfunction!(fre_expected, m)?)?;
    m.add_function(wrap_pyfunction!(tre_expected, m)?)?;
    m.add_function(wrap_pyfunction!(pivot, m)?)?;
    m.add_function(wrap_pyfunction!(spin, m)?)?;
    m.add_function(wrap_pyfunction!(marker_check, m)?)?;
    m.add_function(wrap_pyfunction!(marker_design, m)?)?;
    m.add_function(wrap_pyfunction!(run_scenario_raw, m)?)?;
    m.add_class::<Lab>()?;
    Ok(())
}
