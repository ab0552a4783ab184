//! Rerun recording of a scenario run (`navtwin run … --rrd FILE`): trial 0 only, through
//! navtwin-viz, with no effect on what the run computes.
//!
//! The runner opens a [`Recording`] from the run's [`VizOptions`] and runs trial 0 with
//! [`Recording::run`]: on a dedicated rayon pool whose threads all see the recording as
//! their current one, so the studies' own parallel loops log too. The hooks below
//! ([`lab`], [`tracker_frames`], [`tracker_frame`], [`mockup_fiducials`], [`pivot`],
//! [`registration_grid`], [`robot_joints`], [`scalar`], [`event`]) are free functions that
//! return at once when the current thread has no recording (every thread of an unrecorded
//! run, and the threads of trials 1…N), so a run without a viz flag computes and writes the
//! same bytes as before and pays one thread-local read per hook.
//!
//! Timelines: `frame` counts the tracker frames of the run in the order they are logged
//! (every measurement's frames laid end to end, from 0), `sim_time` advances by each
//! frame's own tracker period along the same order. Measurements that the studies run in
//! parallel are laid end to end in the order they finish, so their order in the recording
//! may differ from run to run (the results do not). The world is W, the sim's ground truth.

use crate::error::{LabError, Result};
use nalgebra::Point3;
use navtwin_core::{Joints, Pose, TrackerFrame};
use navtwin_sim::kr6::{Kr6, Primitive};
use navtwin_sim::rig::Rig;
use navtwin_viz::{
    CameraIntrinsics, ErrorScale, EventKind, EventLevel, FiducialError, LinkVisual,
    PointerCalibrationView, Shape, TriMesh, Viz, VizOptions,
};
use std::cell::RefCell;
use std::sync::{Arc, Mutex};

/// `--viz-every` of a run when the flag is left at 1: a run's tracker frames are logged one
/// in this many (the recording stays within 20 % of the run's time, docs/viz.md "Cost").
pub const RUN_VIZ_EVERY: u64 = 100;

/// Largest error (mm) of the colour scales: fiducials and grid points at or above it are red.
pub const ERROR_SCALE_MM: f64 = 1.0;

/// Robot link names as logged (`world/robot/links/{name}`): base, then the links A1…A6 move.
pub const LINK_NAMES: [&str; 7] = ["base", "link1", "link2", "link3", "link4", "link5", "link6"];

/// Tracker period (s) assumed for a measurement's first frame (the V100:R2's 100 Hz).
const DEFAULT_PERIOD_S: f64 = 0.01;

/// The recording of a run and where its timelines stand.
#[derive(Debug)]
pub struct Recording {
    state: Mutex<State>,
}

#[derive(Debug)]
struct State {
    viz: Viz,
    frame: u64,
    time_s: f64,
    last_timestamp_s: Option<f64>,
    period_s: f64,
    cameras_logged: bool,
    robot_logged: bool,
    error: Option<navtwin_viz::VizError>,
}

thread_local! {
    static CURRENT: RefCell<Option<Arc<Recording>>> = const { RefCell::new(None) };
}

impl Recording {
    /// Opens the sinks of `options` for a run named `name`; `None` when no sink is asked
    /// for. `--viz-every 1` (the flag's default) becomes [`RUN_VIZ_EVERY`].
    pub fn open(name: &str, options: &VizOptions) -> Result<Option<Arc<Self>>> {
        if !options.any_sink() {
            return Ok(None);
        }
        let mut options = options.clone();
        if options.every_nth_frame == 1 {
            options.every_nth_frame = RUN_VIZ_EVERY;
        }
        let viz = Viz::new(name, &options)?;
        Ok(Some(Arc::new(Self {
            state: Mutex::new(State {
                viz,
                frame: 0,
                time_s: 0.0,
                last_timestamp_s: None,
                period_s: DEFAULT_PERIOD_S,
                cameras_logged: false,
                robot_logged: false,
                error: None,
            }),
        })))
    }

    /// Runs `f` (trial 0) on a dedicated rayon pool as wide as the current one, every thread
    /// of which logs to this recording; then flushes it and reports the first logging error.
    #[cfg(feature = "parallel")]
    pub fn run<T: Send, E: From<LabError> + Send>(
        self: &Arc<Self>,
        f: impl FnOnce() -> std::result::Result<T, E> + Send,
    ) -> std::result::Result<T, E> {
        let me = Arc::clone(self);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(rayon::current_num_threads())
            .thread_name(|i| format!("navtwin-recorded-{i}"))
            .start_handler(move |_| CURRENT.with(|c| *c.borrow_mut() = Some(Arc::clone(&me))))
            .build()
            .map_err(|e| LabError::procedure("recording thread pool", e.to_string()))?;
        let out = pool.install(f);
        drop(pool);
        let mut state = self
            .state
            .lock()
            .map_err(|_| LabError::procedure("recording", "a logging thread panicked"))?;
        if let Some(e) = state.error.take() {
            return Err(LabError::from(e).into());
        }
        state.viz.flush().map_err(LabError::from)?;
        out
    }
}

/// Runs `f` on the current thread's recording, if any; keeps the first error for
/// [`Recording::run`] to report (logging never changes a study's result).
fn with(f: impl FnOnce(&mut State) -> navtwin_viz::Result<()>) {
    CURRENT.with(|c| {
        let Some(rec) = c.borrow().as_ref().map(Arc::clone) else {
            return;
        };
        let Ok(mut state) = rec.state.lock() else {
            return;
        };
        if let Err(e) = f(&mut state) {
            state.error.get_or_insert(e);
        }
    });
}

impl State {
    /// Advances both timelines by one tracker frame; whether it is sampled.
    fn step(&mut self, f: &TrackerFrame) -> bool {
        if let Some(last) = self.last_timestamp_s {
            let dt = f.timestamp_s - last;
            if dt.is_finite() && dt > 0.0 {
                self.period_s = dt;
            }
            self.frame += 1;
            self.time_s += self.period_s;
        }
        self.last_timestamp_s = Some(f.timestamp_s);
        self.viz.set_time(self.frame, self.time_s)
    }
}

/// The tracker of a trial: its true cameras (`world/cameras/cam{i}`, pose in W and
/// intrinsics) and `W_T_K`. Logged once per run (the first lab built).
pub fn lab(truth: &Rig, k_t_w: &Pose) {
    with(|s| {
        if s.cameras_logged {
            return Ok(());
        }
        s.cameras_logged = true;
        for (i, c) in truth.cameras.iter().enumerate() {
            let k = &c.intrinsics;
            let intrinsics = CameraIntrinsics {
                width_px: k.width_px,
                height_px: k.height_px,
                fx_px: k.f_px,
                fy_px: k.f_px,
                cx_px: k.cx_px,
                cy_px: k.cy_px,
            };
            s.viz.log_camera(&format!("cam{i}"), &c.pose, &intrinsics)?;
        }
        s.viz.log_tracker_placement(&k_t_w.inverse())
    });
}

/// One measurement's tracker frames, laid end to end on the timelines (decimated).
pub fn tracker_frames(frames: &[TrackerFrame]) {
    with(|s| {
        s.last_timestamp_s = None;
        for f in frames {
            if s.step(f) {
                s.viz.log_tracker_frame(f)?;
            }
        }
        Ok(())
    });
}

/// One tracker frame of a measurement that keeps no recording; `first` starts a new one.
pub fn tracker_frame(f: &TrackerFrame, first: bool) {
    with(|s| {
        if first {
            s.last_timestamp_s = None;
        }
        if s.step(f) {
            s.viz.log_tracker_frame(f)?;
        }
        Ok(())
    });
}

/// The mock-up (mesh and pose `W_T_M`) and its 36 nominal fiducials in M coloured by
/// `residuals_mm` (the FRE₃₆ residual of each, mean over the tries) at
/// `world/mockup/fiducials/registration`.
pub fn mockup_fiducials(w_t_m: &Pose, mockup: &navtwin_sim::mockup::Mockup, residuals_mm: &[f64]) {
    with(|s| {
        let mesh = mockup.mesh();
        s.viz.log_mockup_mesh(&TriMesh {
            vertices: &mesh.vertices,
            triangles: &mesh.triangles,
            normals: None,
        })?;
        s.viz.log_mockup_pose(w_t_m)?;
        let fiducials: Vec<FiducialError> = mockup
            .nominal
            .iter()
            .zip(residuals_mm)
            .map(|(m_p, &error_mm)| FiducialError {
                m_p: *m_p,
                error_mm,
                registered: true,
            })
            .collect();
        s.viz.log_fiducial_errors(
            &fiducials,
            &ErrorScale {
                max_mm: ERROR_SCALE_MM,
            },
        )
    });
}

/// A pivot calibration: the poses `K_T_I` with the fitted tip and pivot (K), or, when it
/// was refused, the poses and a `calibration_refused` event with the reason.
pub fn pivot_result(
    k_t_i: &[Pose],
    cal: &std::result::Result<navtwin_core::PivotCalibration, navtwin_core::CoreError>,
) {
    with(|s| {
        let fit = cal.as_ref().ok();
        s.viz.log_pointer_calibration(&PointerCalibrationView {
            k_t_i,
            i_p_tip: fit.map(|c| Point3::from(c.tip_in_marker)),
            k_p_pivot: fit.map(|c| c.pivot_in_tracker),
            k_shaft_axis: None,
        })?;
        match cal {
            Ok(c) => s
                .viz
                .log_scalar("pointer/pivot_mean_distance_mm", c.mean_distance),
            Err(e) => s.viz.log_event(
                EventKind::CalibrationRefused,
                EventLevel::Warn,
                &format!("pivot calibration refused ({} poses): {e}", k_t_i.len()),
            ),
        }
    });
}

/// The robot registration grid: measured sphere centres in K coloured by their residual.
pub fn registration_grid(measured_k: &[Point3<f64>], residuals_mm: &[f64]) {
    with(|s| {
        s.viz.log_registration_grid(
            measured_k,
            residuals_mm,
            &ErrorScale {
                max_mm: ERROR_SCALE_MM,
            },
        )
    });
}

/// The robot at joint state `q`: its base `W_T_R` and primitive visuals once, then the link
/// poses `R_T_link` (decimated: one robot step is one frame of the `frame` timeline).
pub fn robot_joints(kr6: &Kr6, w_t_r: &Pose, q: &Joints) {
    with(|s| {
        if !s.robot_logged {
            s.robot_logged = true;
            s.viz.log_robot_base(w_t_r)?;
            let visuals: Vec<LinkVisual> = kr6
                .visuals
                .iter()
                .filter_map(|v| {
                    Some(LinkVisual {
                        link: LINK_NAMES.get(v.link)?,
                        link_t_visual: v.origin,
                        shape: shape(&v.primitive),
                        color: [255, 140, 0],
                    })
                })
                .collect();
            s.viz.log_robot_shapes(&visuals)?;
        }
        s.frame += 1;
        s.time_s += s.period_s;
        s.last_timestamp_s = None;
        if s.viz.set_time(s.frame, s.time_s) {
            let links: Vec<(&str, Pose)> =
                LINK_NAMES.iter().copied().zip(kr6.link_poses(q)).collect();
            s.viz.log_robot_links(&links)?;
        }
        Ok(())
    });
}

/// A URDF primitive as a viz shape (a capsule drawn as its cylinder of full length).
fn shape(p: &Primitive) -> Shape {
    match *p {
        Primitive::Cuboid { half_extents } => Shape::Box {
            half_extents_mm: half_extents.into(),
        },
        Primitive::Cylinder {
            radius,
            half_height,
        } => Shape::Cylinder {
            radius_mm: radius,
            length_mm: 2.0 * half_height,
        },
        Primitive::Capsule {
            radius,
            half_height,
        } => Shape::Cylinder {
            radius_mm: radius,
            length_mm: 2.0 * (half_height + radius),
        },
        Primitive::Ball { radius } => Shape::Sphere { radius_mm: radius },
    }
}

/// An error series value `series/{name}` at the current time.
pub fn scalar(name: &str, value: f64) {
    with(|s| s.viz.log_scalar(name, value));
}

/// An event (`events/{kind}`) at the current time.
pub fn event(kind: EventKind, level: EventLevel, text: &str) {
    with(|s| s.viz.log_event(kind, level, text));
}
