//! The person at the lab, as a procedure speaks to them: a [`Step`] (the instruction shown
//! and the [`Act`] done), the [`Operator`] who does it, the [`Dwell`] rule by which the
//! tracker says a hand-held step is being done, and the operators of a terminal
//! ([`Prompt`], [`Timed`], [`Dwelling`]). A leaf of the crate: the bench, the device set,
//! the stage and the stand-in all speak it, and it imports none of them.

use crate::error::{LabError, Result};
use crate::params::HandParams;
use crate::scenes::ToolScene;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::time::Duration;

/// What the operator does in a step: the simulated world of it (the sim acts it; the
/// stand-in operator of an emulated lab, [`crate::stand_in`], acts it the same way).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Act {
    /// A tool held in the hand, moving as the simulated hand moves it.
    Hand(ToolScene),
    /// A tool set down to stand in view (the mobile mock-up with its marker Mi).
    Stand(ToolScene),
    /// Spheres mounted on the robot's flange (centres in F), every other marker taken out of
    /// the volume (the one-marker rule of §7): nothing in the hand, nothing standing.
    OnFlange {
        /// Sphere centres in the flange frame F (mm).
        spheres_f: Vec<Point3<f64>>,
        /// Sphere radius (mm).
        radius_mm: f64,
    },
    /// The hand-held tool put down out of view and the flange cleared of markers.
    Clear,
}

/// One hand-held step of a procedure: what the operator is told and what is done.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// The instruction shown to the operator.
    pub instruction: String,
    /// What is done.
    pub act: Act,
}

impl Step {
    /// A step with the tool in the hand.
    pub fn hand(instruction: impl Into<String>, scene: ToolScene) -> Self {
        Self {
            instruction: instruction.into(),
            act: Act::Hand(scene),
        }
    }

    /// A step that sets a tool down to stand in view.
    pub fn stand(instruction: impl Into<String>, scene: ToolScene) -> Self {
        Self {
            instruction: instruction.into(),
            act: Act::Stand(scene),
        }
    }

    /// Gives the tool in hand the grip of its trial (`{label}/grip`, see
    /// [`crate::occlusion::OcclusionParams::grip_for`]) when `hand`'s occlusion model is on;
    /// any other step, or the model off, is left as it is.
    pub fn hold(&mut self, hand: &HandParams, seed: u64, label: &str) -> Result<()> {
        if let (Some(o), Act::Hand(scene)) = (&hand.occlusion, &mut self.act) {
            scene.grip = o.grip_for(&scene.spheres_u(), seed, label)?;
        }
        Ok(())
    }
}

/// The person at the lab: does a [`Step`] and says when the tracker may record.
pub trait Operator: Send {
    /// Returns once the step is being done (the tool placed, the pivoting started), or,
    /// for an operator with a [`Dwell`] rule, once the step has been shown.
    fn perform(&mut self, step: &Step) -> Result<()>;

    /// The rule by which the tracker, not the operator, says a hand-held step is being
    /// done (none: [`Operator::perform`] returning says so).
    fn dwell(&self) -> Option<Dwell> {
        None
    }
}

/// When a hand-held step counts as being done, read off the tracker: the tool's body
/// tracked in every frame for `dwell_s` and, for a held or standing tool, its origin within
/// `still_mm` of its mean over them (a pivoting or spinning tool only needs to be tracked).
/// Defaults (our choice): 1 mm and 1 s — the hand's tremor at the marker is ~0.05 mm RMS
/// (`params.toml` `hand.tremor_mm`), a tool being carried moves tens of mm in a second.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Dwell {
    /// Largest distance of the body's origin from its mean over the dwell (mm).
    pub still_mm: f64,
    /// How long the tool must be tracked (and still) (s).
    pub dwell_s: f64,
    /// Longest wait for it before the procedure gives up (s).
    pub timeout_s: f64,
}

impl Default for Dwell {
    fn default() -> Self {
        Self {
            still_mm: 1.0,
            dwell_s: 1.0,
            timeout_s: 120.0,
        }
    }
}

impl Dwell {
    /// Refuses non-positive or non-finite values.
    pub fn validate(&self) -> Result<()> {
        let ok = navtwin_core::finite::is_positive;
        if ok(self.still_mm) && ok(self.dwell_s) && ok(self.timeout_s) {
            Ok(())
        } else {
            Err(LabError::invalid(
                "operator",
                "still_mm, dwell_s and timeout_s must be finite and > 0",
            ))
        }
    }

    /// True when `origins_k` (the body's origin in the last frames, all tracked) are a
    /// dwell: for `still`, each within `still_mm` of their mean.
    pub fn holds(&self, origins_k: &[Point3<f64>], still: bool) -> bool {
        if origins_k.is_empty() || !still {
            return !origins_k.is_empty();
        }
        let mean = navtwin_core::registration::centroid(origins_k);
        origins_k.iter().all(|p| (p - mean).norm() <= self.still_mm)
    }
}

/// Shows an instruction to the person at the terminal, on standard error beside the
/// prompts' standard input. It is the terminal operators' conversation with that person,
/// not a log line, so it is shown whatever `RUST_LOG` filters; a terminal that cannot be
/// written to fails the step (where `eprintln!` would panic).
fn tell(instruction: std::fmt::Arguments<'_>) -> Result<()> {
    writeln!(std::io::stderr().lock(), "{instruction}")
        .map_err(|e| LabError::Operator(format!("terminal: {e}")))
}

/// Shows each step on the terminal; hand-held steps are then detected by their [`Dwell`],
/// steps on the robot wait for Enter (the robot moves next: a person says so).
#[derive(Debug, Clone, Copy, Default)]
pub struct Dwelling(pub Dwell);

impl Operator for Dwelling {
    fn perform(&mut self, step: &Step) -> Result<()> {
        match step.act {
            Act::Hand(_) | Act::Stand(_) => tell(format_args!(
                "{}; recording once it is held still for {:.1} s",
                step.instruction, self.0.dwell_s
            )),
            Act::OnFlange { .. } | Act::Clear => Prompt.perform(step),
        }
    }

    fn dwell(&self) -> Option<Dwell> {
        Some(self.0)
    }
}

/// Prints the instruction and waits for Enter on standard input.
#[derive(Debug, Clone, Copy, Default)]
pub struct Prompt;

impl Operator for Prompt {
    fn perform(&mut self, step: &Step) -> Result<()> {
        tell(format_args!("{}; press Enter when ready", step.instruction))?;
        let mut line = String::new();
        let n = std::io::stdin()
            .lock()
            .read_line(&mut line)
            .map_err(|e| LabError::Operator(format!("prompt: {e}")))?;
        if n == 0 {
            return Err(LabError::Operator(
                "standard input closed (use a timed operator)".into(),
            ));
        }
        Ok(())
    }
}

/// Prints the instruction and gives the operator a fixed time to do it (non-interactive).
#[derive(Debug, Clone, Copy)]
pub struct Timed {
    /// Seconds allowed for each step.
    pub dwell_s: f64,
}

impl Operator for Timed {
    fn perform(&mut self, step: &Step) -> Result<()> {
        tell(format_args!(
            "{}; recording in {:.1} s",
            step.instruction, self.dwell_s
        ))?;
        std::thread::sleep(Duration::from_secs_f64(self.dwell_s.max(0.0)));
        Ok(())
    }
}
