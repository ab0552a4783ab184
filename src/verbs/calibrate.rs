//! `navtwin calibrate pointer | mockup | robot --config CFG [--out DIR]`: one of the lab's
//! calibrations on the devices CFG names (the simulated lab, the emulated lab, the real
//! lab), its file written atomically only when it passes its gate (docs/live.md "Going
//! live"). While the tracker records, a spinner counts the frames; at the end one summary
//! line of figures. A failed gate exits 1 with the reason and writes nothing.
//!
//! `mockup --phantom FILE` touches and registers the fiducials of a Slicer markups file
//! (`.mrk.json` or `.fcsv`, docs/slicer.md "Markups") instead of the thesis mock-up's;
//! `--markups-out DIR` also writes the touched fiducials (`measured.mrk.json`) and the
//! design registered onto them (`registered.mrk.json`), both in the mock-up marker's frame.
//!
//! `robot --plan` prints the grid the robot would drive (`[procedures.robot_grid]`: how
//! many points, where, and each refused point's limit) and exits without opening a device:
//! 0 when every point passes, 1 otherwise. SIGINT or SIGTERM during a calibration stops the
//! robot and exits 1 saying so (`navtwin live`'s handler, [`super::signal_flag`]).

use super::{CliError, VerbResult};
use indicatif::{ProgressBar, ProgressStyle};
use navtwin_core::TrackerFrame;
use navtwin_devices::markups::{Markups, read_phantom};
use navtwin_lab::live::calibrate::{Gates, GridPlan, Procedure, Start, calibrate, plan_robot_grid};
use navtwin_lab::observe::{Observer, set_thread_observer};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Arguments of `navtwin calibrate`.
#[derive(clap::Args)]
pub struct Args {
    /// Which calibration.
    #[arg(value_enum)]
    procedure: Which,
    /// The live configuration naming the devices and the calibration files.
    #[arg(long)]
    config: PathBuf,
    /// Write the files into this folder (their names kept) instead of the configured paths.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Gate on the pivot's mean tip-to-pivot distance (mm).
    #[arg(long, default_value_t = Gates::default().pivot_max_mm)]
    pivot_max_mm: f64,
    /// Gate on the robot registration's FRE (mm).
    #[arg(long, default_value_t = Gates::default().robot_fre_max_mm)]
    robot_fre_max_mm: f64,
    /// `mockup`: the phantom's fiducials from a Slicer markups file (.mrk.json or .fcsv)
    /// instead of the thesis mock-up's.
    #[arg(long)]
    phantom: Option<PathBuf>,
    /// `mockup`: write measured.mrk.json and registered.mrk.json into this folder.
    #[arg(long)]
    markups_out: Option<PathBuf>,
    /// `robot`: print the grid and each point's verdict, and exit without moving.
    #[arg(long)]
    plan: bool,
}

/// The calibrations.
#[derive(Clone, Copy, clap::ValueEnum)]
enum Which {
    /// Pivot calibration of the pointer → the stylus file (I_T_U).
    Pointer,
    /// Fiducial touches → the reference file (Mi_T_M) and the verification.
    Mockup,
    /// The apparatus grid → the environment file (R_T_K).
    Robot,
}

/// Counts the frames the procedure records on a spinner.
struct Frames(ProgressBar);

impl Observer for Frames {
    fn tracker_frames(&self, frames: &[TrackerFrame]) {
        self.0.inc(frames.len() as u64);
    }
    fn tracker_frame(&self, _frame: &TrackerFrame, _first: bool) {
        self.0.inc(1);
    }
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    let cfg = super::live_config(&a.config)?;
    let phantom = match &a.phantom {
        None => None,
        Some(_) if !matches!(a.procedure, Which::Mockup) => {
            return Err(CliError::Check(
                "--phantom is for `calibrate mockup`".into(),
            ));
        }
        Some(path) => Some(read_phantom(path)?),
    };
    if a.plan {
        if !matches!(a.procedure, Which::Robot) {
            return Err(CliError::Check("--plan is for `calibrate robot`".into()));
        }
        let start = if cfg.devices.robot.kind() == "sim" {
            Start::Home
        } else {
            Start::Unknown
        };
        let plan = plan_robot_grid(&cfg, start, None)?;
        print_plan(&plan);
        return plan.refuse().map_err(Into::into);
    }
    let procedure = match a.procedure {
        Which::Pointer => Procedure::Pointer,
        Which::Mockup => Procedure::Mockup,
        Which::Robot => Procedure::Robot,
    };
    let gates = Gates {
        pivot_max_mm: a.pivot_max_mm,
        robot_fre_max_mm: a.robot_fre_max_mm,
    };
    let bar = ProgressBar::new_spinner().with_style(
        ProgressStyle::with_template("{spinner} {msg}: {pos} tracker frames ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.set_message(format!("calibrate {procedure:?}").to_lowercase());
    bar.enable_steady_tick(Duration::from_millis(200));
    set_thread_observer(Some(Arc::new(Frames(bar.clone()))));
    let halt = super::signal_flag("calibrate", ": it will not stop the robot");
    let start = Instant::now();
    let result = calibrate(
        &cfg,
        procedure,
        &gates,
        a.out.as_deref(),
        phantom.as_ref(),
        &halt,
    );
    set_thread_observer(None);
    bar.finish_and_clear();
    let mut done = result?;
    if let (Some(dir), Some(points)) = (&a.markups_out, &done.points) {
        for (name, p) in [
            ("measured", &points.measured),
            ("registered", &points.registered),
        ] {
            let path = dir.join(format!("{name}.mrk.json"));
            Markups::from_positions(name, p).write_mrk_json(&path)?;
            done.files.push(path);
        }
    }
    let figures: Vec<String> = done
        .figures
        .iter()
        .map(|(name, v)| format!("{name} {v:.3} mm"))
        .collect();
    let files: Vec<String> = done.files.iter().map(|p| p.display().to_string()).collect();
    println!(
        "navtwin calibrate {}: {} in {:.1} s → {}",
        format!("{:?}", done.procedure).to_lowercase(),
        figures.join(", "),
        start.elapsed().as_secs_f64(),
        files.join(", ")
    );
    Ok(())
}

/// The plan on stdout: the grid, every point (visiting order) with its flange command or
/// its refusal, and what is checked only before the first motion.
fn print_plan(plan: &GridPlan) {
    let g = &plan.grid;
    let [sx, sy, sz] = g.spacing_mm();
    let [cx, cy, cz] = g.centre_r_mm;
    println!(
        "navtwin calibrate robot --plan: {} points ({} × {} × {}, spacing {sx:.1} × {sy:.1} × {sz:.1} mm, {} sub-volumes) about ({cx:.1}, {cy:.1}, {cz:.1}) mm in R; {} frames a point, dwell {:.1} s, apparatus {:.3} mm",
        plan.points.len(),
        g.points[0],
        g.points[1],
        g.points[2],
        g.subvolumes.iter().product::<usize>(),
        g.frames_per_point,
        g.dwell_s,
        g.apparatus_length_mm,
    );
    for (n, p) in plan.points.iter().enumerate() {
        let s = p.sphere_r;
        let at = format!(
            "point {:>4} {:?}: sphere at ({:.1}, {:.1}, {:.1}) mm",
            n + 1,
            p.index,
            s.x,
            s.y,
            s.z
        );
        match &p.refused {
            Some(why) => println!("{at}: REFUSED: {why}"),
            None => {
                let f = p.target.r_t_f.translation();
                let branch = match (p.target.status, p.target.turn) {
                    (Some(st), Some(t)) => format!(" (S {st}, T {t})"),
                    _ => String::new(),
                };
                println!(
                    "{at}: flange at ({:.1}, {:.1}, {:.1}) mm{branch}",
                    f.x, f.y, f.z
                );
            }
        }
    }
    let refused = plan.refused().count();
    println!("{} of {} points refused", refused, plan.points.len());
    if plan.start == Start::Unknown {
        println!(
            "checked before the first motion, with the robot connected: the way from where it stands to the first point (envelope.max_step_mm, envelope.clearance_mm) and the controller's mode and override (envelope.allowed_modes, max_override_percent, max_stop_distance_mm)"
        );
    }
}
