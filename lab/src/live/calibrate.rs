//! `navtwin calibrate pointer | mockup | robot`: one of the lab's calibrations
//! ([`crate::startup`]) on whatever devices a live configuration names — the
//! simulated lab in process, the emulated lab over the wire, the real lab — written to the
//! file the navigation service reads, only when it passes its quality gate:
//! - `pointer` → the stylus file (`I_T_U`, `stylus_calib_trans.csv`); gate: the pivot's
//!   mean tip-to-pivot distance;
//! - `mockup` → the reference file (`Mi_T_M`, `reference_calib_trans.csv`) and the
//!   verification file (FRE of the touched fiducials and TRE of random halves, dated);
//!   gate: the verification against `[safety]`'s band; needs the stylus file;
//! - `robot` → the environment file (`R_T_K`, `environment_calib_trans.csv`); gate: the
//!   registration's FRE. The grid is `[procedures.robot_grid]` (in R; the simulated cell's
//!   own with a simulated robot) and goes through the service's guards before the first
//!   motion ([`plan_robot_grid`]): every point through the envelope over R (the grid's box,
//!   the cell's obstacles, the tilt, `envelope.max_step_mm` between points, the clearance
//!   of the PTP between them) and the KR6's reach, the controller's mode and override
//!   through `envelope.allowed_modes`, `max_override_percent` and `max_stop_distance_mm`.
//!   While it runs, the robot's heartbeat is beaten ([`LiveDevices::keep_alive`]), and the
//!   halt flag (SIGINT, SIGTERM in `navtwin calibrate`) stops the robot and ends it.
//!
//! A phantom of one's own replaces the thesis' mock-up for `mockup` when its fiducials are
//! given ([`Phantom`], read from a Slicer markups file: `navtwin calibrate mockup
//! --phantom`, else the configuration's `[calibration] phantom`): they are the design the touches are registered and verified against (in
//! the file's RAS frame, `navtwin_devices::markups`), touched in file order, where the
//! phantom stands on the mock-up's mount (its fiducials' centroid on the mock-up's). The calibration then also
//! reports the touched fiducials and the registered design in Mi ([`FiducialPoints`]).
//!
//! The procedure's settings (frames per point, fiducials, seed) are the configuration's
//! `[procedures]` keys, each left out its `[sim]` section's, or the defaults when there is
//! none (the real lab, with the built-in parameter file): the same settings the service's
//! simulated start-up calibration uses unless `[procedures]` says otherwise
//! ([`LabSections::procedure_settings`]).

use super::sections::LabSections;
use crate::bench::{BodyNames, LiveDevices, Optics, operator_of};
use crate::device_set::RobotConfig;
use crate::operator::{Act, Step};
use crate::params::ErrorParams;
use crate::placement::Mount;
use crate::procedures::fiducials::{MockupStation, TouchSettings};
use crate::procedures::pointer::{CalibratedPointer, define_pointer};
use crate::procedures::robot_grid::{GridSettings, Planned};
use crate::robot_cell::{APPARATUS_SPHERE_RADIUS_MM, RobotCell};
use crate::seeds::stage_seed;
use crate::startup::{self, ProcedureSettings};
use crate::world::SimLab;
use nalgebra::{Point3, Vector3};
use navtwin_core::envelope::{ControllerSpeed, Cuboid, Envelope, EnvelopeSettings, Violation};
use navtwin_core::{CalibrationSet, CartesianTarget, Joints, Pose, RobotState};
use navtwin_devices::calibration_files::read_calibration;
use navtwin_devices::markups::read_phantom;
use navtwin_model::phantom::Phantom;
use navtwin_nav::LiveConfig;
use navtwin_nav::error::LiveError;
use navtwin_nav::kinematics::{Kinematics, Kr6Reach};
use navtwin_nav::motion_path::joint_path;
use navtwin_nav::session::save_calibration;
use navtwin_sim::mockup::Mockup;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use thiserror::Error;

/// Which calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Procedure {
    /// Pivot calibration of the pointer → `I_T_U`.
    Pointer,
    /// Fiducial touches → `Mi_T_M` and the verification.
    Mockup,
    /// The apparatus grid → `R_T_K`.
    Robot,
}

/// The quality gates a calibration must pass before its file is written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gates {
    /// Largest pivot mean tip-to-pivot distance (mm). Default 0.5: twice the twin's
    /// 0.24 mm and five times the thesis' 0.06–0.09 mm, a gate against a slipped tip, not a
    /// figure of merit (our choice).
    pub pivot_max_mm: f64,
    /// Largest robot-registration FRE (mm). Default 1.0: the navigation band the service's
    /// verification uses (our choice; thesis robot FRE ≈ 0.35 mm).
    pub robot_fre_max_mm: f64,
}

impl Default for Gates {
    fn default() -> Self {
        Self {
            pivot_max_mm: 0.5,
            robot_fre_max_mm: 1.0,
        }
    }
}

/// Why a calibration wrote no file.
#[derive(Debug, Error)]
pub enum CalibrateError {
    /// The calibration was measured but failed its gate.
    #[error("{what} {value:.3} mm is over its gate of {limit:.3} mm: no file written")]
    Refused {
        /// The figure.
        what: &'static str,
        /// Its value (mm).
        value: f64,
        /// The gate (mm).
        limit: f64,
    },
    /// The verification failed: no file written.
    #[error("{0}: no file written")]
    Unverified(#[from] navtwin_core::VerificationFailed),
    /// The stylus calibration the mock-up needs is missing or unreadable.
    #[error("the mock-up touches need the pointer calibration ({path}): {source}")]
    NeedsPointer {
        /// The stylus file.
        path: PathBuf,
        /// Why it could not be read.
        source: navtwin_devices::calibration_files::CalibrationFileError,
    },
    /// The configuration's phantom (`[calibration] phantom`) could not be read.
    #[error("calibration.phantom: {0}")]
    Phantom(#[from] navtwin_devices::markups::MarkupsError),
    /// `calibrate robot` on the lab's robot without a configured grid.
    #[error(
        "calibrate robot on the lab's robot needs its grid: set [procedures.robot_grid] (centre_r_mm, size_mm, points, frames_per_point, box_min_r_mm, box_max_r_mm; docs/live.md, \"Going live in a day\")"
    )]
    NoGrid,
    /// `calibrate robot` with a live tracker and the simulated robot (a dry run): the
    /// cameras cannot see the simulated robot's apparatus.
    #[error(
        "calibrate robot needs the lab's robot ([robot] kind = \"kukavarproxy\"): the cameras cannot see a simulated robot's apparatus (a dry run keeps the R_T_K of the lab's last registration)"
    )]
    NoRobot,
    /// Grid points the envelope or the reach refuses, or a controller it refuses: nothing
    /// moved.
    #[error(
        "the robot grid is refused before the first motion ({refused} of {points} points; `navtwin calibrate robot --plan` lists them): {first}"
    )]
    GridRefused {
        /// Points refused.
        refused: usize,
        /// Points of the grid.
        points: usize,
        /// The first refusal.
        first: String,
    },
    /// The devices, the procedure or the files failed.
    #[error(transparent)]
    Live(#[from] LiveError),
}

impl From<crate::LabError> for CalibrateError {
    fn from(e: crate::LabError) -> Self {
        Self::Live(e.into())
    }
}

/// What a calibration measured and wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibrated {
    /// The calibration.
    pub procedure: Procedure,
    /// The figures, as `(name, value mm)`, in the order a summary line gives them.
    pub figures: Vec<(&'static str, f64)>,
    /// The files written.
    pub files: Vec<PathBuf>,
    /// The fiducials of `mockup`: measured and the design registered onto them.
    pub points: Option<FiducialPoints>,
}

/// The fiducials of a mock-up calibration, both in Mi (K on a fixed mount), in design
/// order: what Slicer shows over each other when the registration is good.
#[derive(Debug, Clone, PartialEq)]
pub struct FiducialPoints {
    /// The touched fiducials, tip averaged.
    pub measured: Vec<Point3<f64>>,
    /// The design's fiducials mapped by the registration (`Mi_T_M · p`).
    pub registered: Vec<Point3<f64>>,
}

/// The mock-up `station` holding `phantom` instead: the design is the phantom's fiducials,
/// and the part as made has them where the mock-up's fiducials stand, their centroid on the
/// mock-up's (a shift the registration recovers; marker and mount are the mock-up's).
fn phantom_station(phantom: &Phantom, mut station: MockupStation) -> MockupStation {
    let made = &station.mockup.fiducials;
    let shift = made.iter().map(|q| q.coords).sum::<Vector3<f64>>() / made.len().max(1) as f64
        - phantom.centroid().coords;
    station.mockup.nominal.fiducials = phantom.fiducials().to_vec();
    station.mockup.fiducials = phantom.fiducials().iter().map(|p| p + shift).collect();
    station
}

/// The bench of a configuration: the simulated lab, or the live devices.
enum Bench {
    Sim(Box<SimLab>),
    Live {
        devices: Box<LiveDevices>,
        params: Box<ErrorParams>,
    },
}

impl Bench {
    fn open(cfg: &LiveConfig, halt: &Arc<AtomicBool>) -> Result<Self, CalibrateError> {
        let lab = LabSections::of(cfg)?;
        let settings = lab.sim_settings();
        let devices = LiveDevices::open(&lab.device_set(cfg), operator_of(&lab.operator))?;
        Ok(match devices {
            None => Bench::Sim(Box::new(SimLab::new(&settings)?)),
            Some(devices) => {
                Bench::Live {
                    devices: Box::new(devices.with_halt(Arc::clone(halt)).with_body_names(
                        BodyNames {
                            pointer: cfg.navigation.stylus_body.clone(),
                            mockup: cfg.navigation.reference_body.clone(),
                        },
                    )),
                    params: Box::new(match &lab.sim {
                        Some(sim) => ErrorParams::load(&sim.params, &toml::Table::new())?,
                        None => ErrorParams::builtin()?,
                    }),
                }
            }
        })
    }

    fn optics(&self) -> Optics<'_> {
        match self {
            Bench::Sim(lab) => Optics::Sim(&lab.tracker),
            Bench::Live { devices, .. } => Optics::Live(devices),
        }
    }

    fn params(&self) -> &ErrorParams {
        match self {
            Bench::Sim(lab) => &lab.params,
            Bench::Live { params, .. } => params,
        }
    }
}

/// The configuration with its calibration files moved into `out` (their names kept).
fn with_files_in(cfg: &LiveConfig, out: &Path) -> LiveConfig {
    let mut c = cfg.clone();
    let cal = &mut c.calibration;
    let verification = cal.verification_file();
    let into = |p: &Path| out.join(p.file_name().unwrap_or(p.as_os_str()));
    cal.environment = into(&cal.environment);
    cal.reference = into(&cal.reference);
    cal.stylus = into(&cal.stylus);
    cal.verification = Some(into(&verification));
    c
}

/// Runs `procedure` on the devices of `cfg` and, when it passes its gate, writes its files
/// to `cfg`'s `[calibration]` paths (or under `out`, with the same names). The mock-up is
/// `phantom`, else the configuration's `[calibration] phantom`, else the thesis' mock-up.
/// Raising `halt` (a signal handler's flag) stops the robot and ends the procedure with
/// `LabError::Halted`; nothing is written then.
pub fn calibrate(
    cfg: &LiveConfig,
    procedure: Procedure,
    gates: &Gates,
    out: Option<&Path>,
    phantom: Option<&Phantom>,
    halt: &Arc<AtomicBool>,
) -> Result<Calibrated, CalibrateError> {
    let cfg = out.map_or_else(|| cfg.clone(), |dir| with_files_in(cfg, dir));
    let settings = LabSections::of(&cfg)?.procedure_settings();
    let bench = Bench::open(&cfg, halt)?;
    let optics = bench.optics();
    let params = bench.params();
    let pointer = params.pointer_tool();
    let c = &cfg.calibration;
    let mut cal = CalibrationSet::default();
    let mut points = None;
    let (figures, files) = match procedure {
        Procedure::Pointer => {
            let p = startup::pointer(optics, params, &pointer, settings)?;
            gate("pivot mean", p.pivot_mean_mm, gates.pivot_max_mm)?;
            cal.i_t_u = Some(startup::i_t_u(&p));
            (
                vec![("pivot mean", p.pivot_mean_mm)],
                vec![c.stylus.clone()],
            )
        }
        Procedure::Mockup => {
            let i_t_u =
                read_calibration(&c.stylus).map_err(|source| CalibrateError::NeedsPointer {
                    path: c.stylus.clone(),
                    source,
                })?;
            let station = match &bench {
                Bench::Sim(lab) => lab.station.clone(),
                Bench::Live { .. } => MockupStation::place(
                    optics,
                    mockup_of(params, &settings),
                    Mount::Mobile,
                    settings.seed,
                )?,
            };
            let configured = match (phantom, &c.phantom) {
                (None, Some(path)) => Some(read_phantom(path)?),
                _ => None,
            };
            let station = match phantom.or(configured.as_ref()) {
                Some(p) => phantom_station(p, station),
                None => station,
            };
            let calibrated = CalibratedPointer {
                body: define_pointer(optics, &pointer, settings.seed)?,
                tip_in_marker: i_t_u.translation(),
                pivot_mean_mm: f64::NAN,
            };
            let m = startup::mockup(
                optics,
                params,
                &station,
                &pointer,
                &calibrated,
                &TouchSettings::default(),
                cfg.safety.verification_limits(),
                settings,
            )?;
            m.verification.check(&cfg.safety.verification_limits())?;
            let figures = vec![
                ("mock-up FRE", m.fre_mm),
                ("verification FRE", m.verification.fre_mm),
                ("verification TRE", m.verification.tre_mm),
            ];
            points = Some(FiducialPoints {
                registered: station.mockup.nominal.fiducials[..m.fiducials]
                    .iter()
                    .map(|p| m.mi_t_m.transform_point(p))
                    .collect(),
                measured: m.measured,
            });
            cal.mi_t_m = Some(m.mi_t_m);
            cal.verification = Some(m.verification);
            (figures, vec![c.reference.clone(), c.verification_file()])
        }
        Procedure::Robot => {
            let grid = grid_settings(&cfg)?;
            let plan = match &bench {
                Bench::Sim(_) => plan_robot_grid(&cfg, Start::Home, None)?,
                Bench::Live { devices, .. } => {
                    let state = devices.robot_state()?.ok_or(CalibrateError::NoRobot)?;
                    let speed = devices.controller_speed()?;
                    plan_robot_grid(&cfg, Start::Robot(state), speed)?
                }
            };
            plan.refuse()?;
            // The grid goes with the plan's Status and Turn: the branch the reach check
            // chose is the one the controller takes (KUKA's Turn rule at A4 = 0°:
            // core::device::kuka_turn; lab/tests/grid_status_turn.rs).
            let planned = Planned {
                targets: Some(plan.points.iter().map(|p| p.target).collect()),
                dwell: grid.dwell(),
            };
            let run = || startup::robot_grid(optics, params, &grid, settings.seed, &planned);
            let r = match &bench {
                Bench::Sim(_) => run(),
                Bench::Live { devices, .. } => with_heartbeat(devices, run),
            }?;
            gate("robot FRE", r.fre_mm, gates.robot_fre_max_mm)?;
            cal.r_t_k = Some(r.r_t_k);
            (vec![("robot FRE", r.fre_mm)], vec![c.environment.clone()])
        }
    };
    put_down(optics, procedure, &settings, params)?;
    save_calibration(&cfg, &cal)?;
    tracing::info!(?procedure, ?figures, "calibration written");
    Ok(Calibrated {
        procedure,
        figures,
        files,
        points,
    })
}

/// Runs `f` while another thread beats the robot's heartbeat and watches the halt flag
/// ([`LiveDevices::keep_alive`]), until `f` returns (or panics).
fn with_heartbeat<T>(devices: &LiveDevices, f: impl FnOnce() -> T) -> T {
    /// Ends the beating when dropped.
    struct Done<'a>(&'a AtomicBool);
    impl Drop for Done<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::SeqCst);
        }
    }
    let done = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| devices.keep_alive(&done));
        let _done = Done(&done);
        f()
    })
}

/// The robot grid `calibrate robot` drives: `[procedures.robot_grid]`, or with the
/// simulated robot the simulated cell's (`startup::sim_grid`).
pub fn grid_settings(cfg: &LiveConfig) -> Result<GridSettings, CalibrateError> {
    let lab = LabSections::of(cfg)?;
    match (&lab.procedures.robot_grid, &cfg.devices.robot) {
        (Some(grid), _) => Ok(grid.clone()),
        (None, RobotConfig::Sim) => Ok(startup::sim_grid(lab.procedure_settings())),
        (None, _) => Err(CalibrateError::NoGrid),
    }
}

/// Where a grid plan starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// Where the robot stands (its state read before the first motion).
    Robot(RobotState),
    /// The KR6's home pose (the simulated cell's robot starts there).
    Home,
    /// Not known (`--plan` without the devices): the way from the robot to the first point
    /// is checked before the first motion.
    Unknown,
}

/// One grid point of a plan, in visiting order.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPoint {
    /// Its grid indices (i, j, k).
    pub index: [usize; 3],
    /// Where the sphere's centre is commanded (R, mm).
    pub sphere_r: Point3<f64>,
    /// The flange command, with the Status and Turn of the branch the reach check chose.
    pub target: CartesianTarget,
    /// Why the envelope or the reach refuses it.
    pub refused: Option<String>,
}

/// A robot grid checked before its first motion.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPlan {
    /// The grid.
    pub grid: GridSettings,
    /// Its points in visiting order.
    pub points: Vec<PlannedPoint>,
    /// Where the plan started from.
    pub start: Start,
    /// The controller's mode and override, or the envelope's limit they break (none: not
    /// read).
    pub speed: Option<Result<ControllerSpeed, Violation>>,
}

impl GridPlan {
    /// The refused points.
    pub fn refused(&self) -> impl Iterator<Item = &PlannedPoint> {
        self.points.iter().filter(|p| p.refused.is_some())
    }

    /// Refuses the grid when a point or the controller is refused.
    pub fn refuse(&self) -> Result<(), CalibrateError> {
        let speed = match &self.speed {
            Some(Err(v)) => Some(grid_violation(v)),
            _ => None,
        };
        let points = self.refused().map(|p| {
            format!(
                "point {:?}: {}",
                p.index,
                p.refused.as_deref().unwrap_or_default()
            )
        });
        match speed.into_iter().chain(points).next() {
            None => Ok(()),
            Some(first) => Err(CalibrateError::GridRefused {
                refused: self.refused().count(),
                points: self.points.len(),
                first,
            }),
        }
    }
}

/// The envelope over R for the grid: `[envelope]`'s limits with the grid's box
/// (`procedures.robot_grid.box_min_r_mm` / `box_max_r_mm`), R's up as the normal the
/// apparatus points against, and the cell's obstacles grown by the sphere's radius as the
/// model; the tool is the apparatus rod (its tip the sphere's centre).
fn grid_envelope(cfg: &LiveConfig, grid: &GridSettings) -> Result<Envelope, CalibrateError> {
    let settings = EnvelopeSettings {
        box_min_mm: grid.box_min_r_mm,
        box_max_mm: grid.box_max_r_mm,
        model_normal: [0.0, 0.0, 1.0],
        ..cfg.envelope.clone()
    };
    let model = grid
        .obstacles_r
        .iter()
        .map(|o| {
            let (lo, hi) = (Vector3::from(o.min_mm), Vector3::from(o.max_mm));
            Cuboid {
                center: Point3::from((lo + hi) / 2.0),
                half_extents: ((hi - lo) / 2.0)
                    .abs()
                    .add_scalar(APPARATUS_SPHERE_RADIUS_MM),
            }
        })
        .collect();
    Envelope::new(settings, model, grid.apparatus_length_mm)
        .map_err(|e| CalibrateError::Live(LiveError::Envelope(e)))
}

/// A violation in the grid's words: the box and the obstacles are
/// `[procedures.robot_grid]`'s, the other limits `[envelope]`'s.
fn grid_violation(v: &Violation) -> String {
    match v {
        Violation::OutsideBox {
            what,
            axis,
            value_mm,
            min_mm,
            max_mm,
        } => {
            let at = if *what == "target" {
                "the sphere's centre"
            } else {
                "the rod, envelope.standoff_mm above the sphere,"
            };
            format!(
                "{at} is outside the grid's box: {axis} = {value_mm:.1} mm in R, allowed {min_mm:.1} to {max_mm:.1} (procedures.robot_grid.box_min_r_mm / box_max_r_mm)"
            )
        }
        Violation::InsideModel { depth_mm, .. } => format!(
            "the apparatus would be {depth_mm:.1} mm inside an obstacle (procedures.robot_grid.obstacles_r, grown by the sphere's radius)"
        ),
        Violation::Clearance {
            distance_mm,
            min_mm,
        } => format!(
            "the way from the previous point passes {distance_mm:.1} mm from an obstacle (envelope.clearance_mm = {min_mm}, procedures.robot_grid.obstacles_r)"
        ),
        other => other.to_string(),
    }
}

/// Checks the grid `calibrate robot` will drive ([`grid_settings`]) before its first
/// motion, point by point in visiting order: the envelope over R (box, obstacles, tilt),
/// the KR6's reach from the previous point's joints (its branch kept for the command), the
/// step from the previous point (`envelope.max_step_mm`) and the clearance of the PTP to it
/// (joint space, sampled every millimetre of the tip), and the controller's `speed` when
/// read. A refused point is listed and the next is checked from the last accepted one.
pub fn plan_robot_grid(
    cfg: &LiveConfig,
    start: Start,
    speed: Option<ControllerSpeed>,
) -> Result<GridPlan, CalibrateError> {
    let grid = grid_settings(cfg)?;
    let envelope = grid_envelope(cfg, &grid)?;
    let kinematics = Kr6Reach::load()?;
    let f_t_tool = Pose::from_translation(Vector3::new(0.0, 0.0, grid.apparatus_length_mm));
    let tip = |r_t_f: &Pose| Point3::from((*r_t_f * f_t_tool).translation());
    let home = RobotCell::lab()?.home;
    let mut from: Option<(Joints, Point3<f64>)> = match start {
        Start::Robot(s) => Some((s.joints, tip(&s.r_t_f))),
        Start::Home => Some((home, tip(&kinematics.flange(&home)))),
        Start::Unknown => None,
    };
    let mut joints = from.map_or(home, |(q, _)| q);
    let mut points = Vec::new();
    let seed = LabSections::of(cfg)?.procedure_settings().seed;
    for pose in grid.grid().poses(seed)? {
        let target = pose.flange_target(grid.apparatus_length_mm);
        let verdict = (|| {
            envelope
                .approach(&(target.r_t_f * f_t_tool))
                .map_err(|v| grid_violation(&v))?;
            let solved = kinematics
                .solve(&target, &joints)
                .map_err(|why| format!("the KR6 cannot take it: {why}"))?;
            if let Some((q, p)) = &from {
                envelope
                    .check_step(p, &pose.intended_r)
                    .map_err(|v| grid_violation(&v))?;
                let path = joint_path(
                    &kinematics,
                    &envelope,
                    &Pose::identity(),
                    &f_t_tool,
                    q,
                    &solved.joints,
                );
                envelope.check_path(&path).map_err(|v| grid_violation(&v))?;
            }
            Ok::<_, String>(solved)
        })();
        let (target, refused) = match verdict {
            Ok(solved) => {
                joints = solved.joints;
                from = Some((solved.joints, pose.intended_r));
                (solved.target, None)
            }
            Err(why) => (target, Some(why)),
        };
        points.push(PlannedPoint {
            index: pose.point.index,
            sphere_r: pose.intended_r,
            target,
            refused,
        });
    }
    let speed = speed.map(|c| envelope.check_speed(&c).map(|()| c));
    Ok(GridPlan {
        grid,
        points,
        start,
        speed,
    })
}

/// After a procedure: the pointer put down and the flange cleared (the stand-in empties
/// its hands; a person is told); after the robot grid, which cleared the volume, the
/// mobile mock-up put back in view for navigation (Mi_T_M is relative to its marker, so
/// where it stands again does not matter).
fn put_down(
    optics: Optics,
    procedure: Procedure,
    settings: &ProcedureSettings,
    params: &ErrorParams,
) -> Result<(), CalibrateError> {
    optics.perform(&Step {
        instruction: "Done: put the pointer down and take the apparatus off the flange".into(),
        act: Act::Clear,
    })?;
    if procedure == Procedure::Robot {
        optics.perform(&Step::stand(
            "Put the mobile mock-up with its marker back in view",
            MockupStation::marker_scene(&mockup_of(params, settings), Mount::Mobile),
        ))?;
    }
    Ok(())
}

/// The CNC mock-up as the procedures' scenes assume it (the simulated lab's part, drawn
/// as [`SimLab::new`] draws it).
fn mockup_of(params: &ErrorParams, settings: &ProcedureSettings) -> Mockup {
    params.cnc_mockup(stage_seed(settings.seed, "mockup"))
}

fn gate(what: &'static str, value: f64, limit: f64) -> Result<(), CalibrateError> {
    if value.is_finite() && value <= limit {
        Ok(())
    } else {
        Err(CalibrateError::Refused { what, value, limit })
    }
}
