//! The lab's three calibrations before navigating, each one procedure on whatever bench the
//! device set names ([`Optics`]: the simulated lab, the emulated lab over the wire, the
//! real lab), from measurements only:
//! - [`pointer`]: `I_T_U` — define the pointer body, pivot it about its seated tip by hand
//!   (thesis §6.3; the algebraic pivot fit of SlicerIGT's pivot calibration);
//! - [`mockup`]: `Mi_T_M` — touch the fiducials with the calibrated pointer, tip averaged in
//!   Mi, registered to the design (§6.5), and the same touches verify the tracker
//!   calibration (FRE of all, TRE of random halves);
//! - [`robot`]: `R_T_K` — the apparatus sphere visits an n×n×n grid, flange down, commanded
//!   with §7.1's compensated length, under the one-marker rule (§7); [`robot_grid`] drives
//!   a configured grid (`[procedures.robot_grid]`) with what its plan checked.
//!
//! [`crate::world::SimLab::calibrate`] runs all three on the simulated lab; `navtwin
//! calibrate pointer|mockup|robot` runs one and writes its file.

use crate::bench::Optics;
use crate::error::Result;
use crate::params::ErrorParams;
use crate::procedures::fiducials::{MockupStation, TouchSettings, touch_fiducials};
use crate::procedures::pointer::{CalibratedPointer, calibrate_pointer};
use crate::procedures::robot_grid::{GridSettings, Planned, register_k_r};
use crate::robot_cell::CUBOID_CENTRE_R;
use crate::seeds::stage_seed;
use nalgebra::Point3;
use navtwin_core::seeded::SeededRng;
use navtwin_core::{Pose, THESIS_HALVES, Verification, VerificationThresholds, register};
use navtwin_devices::clock::unix_now_s;
use navtwin_model::tools::Pointer;
use rand::SeedableRng;

/// The procedures' settings: how many frames a point, which fiducials, which grid, with
/// which apparatus length, on which seed. The simulated lab's come from its `[sim]`
/// section ([`crate::world::SimLabConfig::procedures`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcedureSettings {
    /// Seed of every random draw of the procedures (the hand's, the verification's halves).
    pub seed: u64,
    /// Tracker frames averaged per measured point.
    pub frames_per_point: usize,
    /// The simulated cell's grid: points per axis (n³ points).
    pub robot_grid: usize,
    /// Edge of the simulated cell's grid cube (mm).
    pub robot_grid_mm: f64,
    /// Fiducials touched for `Mi_T_M` and the verification (the first n).
    pub fiducials: usize,
    /// Apparatus length the simulated cell's grid is commanded with (mm).
    pub apparatus_length_mm: f64,
}

impl From<&ProcedureSettings> for ProcedureSettings {
    fn from(s: &ProcedureSettings) -> Self {
        *s
    }
}

/// Frames of the pivot: ten times a point's, at least 100 (a pivot needs more frames than a
/// point).
pub fn pivot_frames(frames_per_point: usize) -> usize {
    (10 * frames_per_point).max(100)
}

/// `I_T_U` of a pointer calibration: the pivot's tip offset in the marker frame (the
/// thesis' `stylus_calib_trans.csv` is a translation).
pub fn i_t_u(cal: &CalibratedPointer) -> Pose {
    Pose::from_translation(cal.tip_in_marker)
}

/// Calibrates the pointer by hand ([`calibrate_pointer`], [`pivot_frames`] frames).
pub fn pointer(
    optics: Optics,
    params: &ErrorParams,
    pointer: &Pointer,
    cfg: impl Into<ProcedureSettings>,
) -> Result<CalibratedPointer> {
    let cfg = cfg.into();
    calibrate_pointer(
        optics,
        &params.hand,
        pointer,
        pivot_frames(cfg.frames_per_point),
        cfg.seed,
    )
}

/// What touching the fiducials found.
#[derive(Debug, Clone, PartialEq)]
pub struct MockupCalibration {
    /// `Mi_T_M` (mobile mount; `K_T_M` on a fixed one).
    pub mi_t_m: Pose,
    /// FRE of the registration (mm).
    pub fre_mm: f64,
    /// The verification of the tracker calibration on the same touches.
    pub verification: Verification,
    /// Fiducials touched.
    pub fiducials: usize,
    /// The touched fiducials as measured (in Mi; in K on a fixed mount), in design order.
    pub measured: Vec<Point3<f64>>,
    /// Holds repeated because the tracker lost the pointer or Mi.
    pub reholds: usize,
}

/// Touches the first `cfg.fiducials` fiducials with the calibrated pointer, registers them
/// to the design and verifies the tracker calibration on them (judged against `limits`,
/// dated now).
#[allow(clippy::too_many_arguments)]
pub fn mockup(
    optics: Optics,
    params: &ErrorParams,
    station: &MockupStation,
    pointer: &Pointer,
    cal: &CalibratedPointer,
    touch: &TouchSettings,
    limits: VerificationThresholds,
    cfg: impl Into<ProcedureSettings>,
) -> Result<MockupCalibration> {
    let cfg = cfg.into();
    let n = cfg.fiducials.min(station.mockup.nominal.fiducials.len());
    let touches = touch_fiducials(
        optics,
        params,
        station,
        pointer,
        cal,
        touch,
        n,
        cfg.frames_per_point,
        cfg.seed,
        0,
    )?;
    let design = &station.mockup.nominal.fiducials[..n];
    let reg = register(&touches.measured, design)?;
    let verification = Verification::measure(
        &touches.measured,
        design,
        THESIS_HALVES,
        limits,
        &mut SeededRng::seed_from_u64(stage_seed(cfg.seed, "verification")),
        unix_now_s(),
    )?;
    Ok(MockupCalibration {
        mi_t_m: reg.fixed_t_moving,
        fre_mm: reg.fre_rms,
        verification,
        fiducials: n,
        reholds: touches.reholds,
        measured: touches.measured,
    })
}

/// What the robot-registration grid found.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotCalibration {
    /// `R_T_K`.
    pub r_t_k: Pose,
    /// FRE of the registration (mm).
    pub fre_mm: f64,
    /// Grid points visited.
    pub points: usize,
    /// Mean fraction of frames kept by the one-marker rule.
    pub kept_fraction: f64,
}

/// The margin of the simulated cell's grid box around its cuboid (mm; our choice: room
/// for the apparatus' 56 mm rod above the top layer).
const SIM_BOX_MARGIN_MM: f64 = 100.0;

/// The simulated cell's grid: `cfg.robot_grid`³ points over a cube of `cfg.robot_grid_mm`
/// about the registration cuboid's centre ([`CUBOID_CENTRE_R`], where the simulated cell
/// puts the cameras' volume), `cfg.frames_per_point` frames, no dwell, its box the cube
/// plus [`SIM_BOX_MARGIN_MM`], no obstacle (the cell models none).
pub fn sim_grid(cfg: impl Into<ProcedureSettings>) -> GridSettings {
    let cfg = cfg.into();
    let (g, edge) = (cfg.robot_grid, cfg.robot_grid_mm);
    let half = 0.5 * edge + SIM_BOX_MARGIN_MM;
    GridSettings {
        centre_r_mm: CUBOID_CENTRE_R,
        size_mm: [edge; 3],
        points: [g; 3],
        subvolumes: [1; 3],
        frames_per_point: cfg.frames_per_point,
        dwell_s: 0.0,
        apparatus_length_mm: cfg.apparatus_length_mm,
        box_min_r_mm: CUBOID_CENTRE_R.map(|c| c - half),
        box_max_r_mm: CUBOID_CENTRE_R.map(|c| c + half),
        obstacles_r: Vec::new(),
    }
}

/// Drives the simulated cell's grid ([`sim_grid`]), flange down, commanding with
/// `cfg.apparatus_length_mm`.
pub fn robot(
    optics: Optics,
    params: &ErrorParams,
    cfg: impl Into<ProcedureSettings>,
) -> Result<RobotCalibration> {
    let cfg = cfg.into();
    robot_grid(
        optics,
        params,
        &sim_grid(cfg),
        cfg.seed,
        &Planned::default(),
    )
}

/// Drives `grid`, flange down, commanding with its apparatus length, with what its plan
/// checked (`planned`: the branches, the dwell), and registers the measured centres onto
/// the commanded ones.
pub fn robot_grid(
    optics: Optics,
    params: &ErrorParams,
    grid: &GridSettings,
    seed: u64,
    planned: &Planned,
) -> Result<RobotCalibration> {
    let run = grid.grid().drive_planned(
        optics,
        &params.robot,
        grid.apparatus_length_mm,
        grid.frames_per_point,
        seed,
        planned,
    )?;
    let intended: Vec<Point3<f64>> = run.visits.iter().map(|v| v.intended_r).collect();
    let reg = register_k_r(&run.measured_k, &intended)?;
    Ok(RobotCalibration {
        r_t_k: reg.fixed_t_moving.inverse(),
        fre_mm: reg.fre_rms,
        points: intended.len(),
        kept_fraction: run.kept_fraction,
    })
}
