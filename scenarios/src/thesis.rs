//! The thesis' figures the twin is compared with, each with its source in the thesis and
//! the band it is judged against.
//!
//! Where the thesis gives several trials, the band is the range of its trials. Where it
//! gives one number, the band is that number ±15 %, the trial-to-trial spread of its own
//! repeated tables (Table 6.6: 0.201–0.237 mm around 0.22 mm); that choice is ours.

use serde::{Deserialize, Serialize};

/// One figure of the thesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThesisFigure {
    /// Key in `summary.json` (mm unless the label says otherwise).
    pub key: &'static str,
    /// What the figure is.
    pub label: &'static str,
    /// The band the twin's value should land in (mm).
    pub band: [f64; 2],
    /// Why the twin may legitimately differ, when the thesis is known to be inconsistent.
    pub note: Option<&'static str>,
}

/// A single thesis number widened to ±15 %.
const fn single(v: f64) -> [f64; 2] {
    [v * 0.85, v * 1.15]
}

/// The twelve figures, in the order of the thesis.
pub const FIGURES: [ThesisFigure; 12] = [
    ThesisFigure {
        key: "spin_rms_hand_mm",
        label: "Spin calibration by hand, RMS (Table 6.4; SlicerIGT's rotation residual, not a length)",
        band: [1.94e-3, 4.76e-3],
        note: None,
    },
    ThesisFigure {
        key: "spin_rms_robot_mm",
        label: "Spin calibration on A6, RMS (Table 6.4; SlicerIGT's rotation residual, not a length)",
        band: [2.12e-3, 2.80e-3],
        note: None,
    },
    ThesisFigure {
        key: "pivot_rms_mm",
        label: "Pivot calibration by hand, RMS (Table 6.5; mean tip-to-pivot distance)",
        band: [60.50e-3, 94.33e-3],
        note: None,
    },
    ThesisFigure {
        key: "fixed_fre36_mm",
        label: "Fixed mock-up, FRE of 36 fiducials (Table 6.6)",
        band: [0.20063, 0.23664],
        note: None,
    },
    ThesisFigure {
        key: "fixed_tre18_mm",
        label: "Fixed mock-up, TRE on the 18 held-out fiducials, halves A/B/C (Table 6.6)",
        band: [0.20189, 0.30472],
        note: None,
    },
    ThesisFigure {
        key: "mobile_fre36_mm",
        label: "Mobile mock-up via Mi, FRE of 36 fiducials (Table 6.7)",
        band: [0.23230, 0.30773],
        note: None,
    },
    ThesisFigure {
        key: "broken_fre36_mm",
        label: "Broken tracker calibration, FRE of 36 fiducials (Table 6.8)",
        band: [2.1751, 2.8454],
        note: None,
    },
    ThesisFigure {
        key: "robot_fre_mm",
        label: "Robot-tracker registration K_T_R, 12x12x12 grid, FRE (§7: 0.350 mm, ±15 %)",
        band: single(0.350),
        note: None,
    },
    ThesisFigure {
        key: "robot_angles_fre_mm",
        label: "K_T_R with ±pi/36 orientation offsets and the 60 mm caliper length, FRE (§7.1: 1.945 mm, ±15 %)",
        band: single(1.945),
        note: Some(
            "docs/lab.md §Apparatus-length compensation: a 3.844 mm length error at ±pi/36 rad gives ~0.5–0.6 mm, not 1.945 mm; \
             see robot_angles_fre_geometric_mm and the angle-spread sweep in apparatus_length",
        ),
    },
    ThesisFigure {
        key: "compensated_fre_mm",
        label: "K_T_R with the swept effective apparatus length, FRE (§7.1: 0.403 mm, ±15 %)",
        band: single(0.403),
        note: None,
    },
    ThesisFigure {
        key: "effective_length_error_mm",
        label: "|estimated - true| apparatus length from the 6th-order fit (no thesis figure; band is our 0–0.1 mm)",
        band: [0.0, 0.1],
        note: None,
    },
    ThesisFigure {
        key: "navigation_tip_error_mm",
        label: "Navigation to the four corner fiducials, worst tip error (§8 gives none; band is our 0–2 mm, the breakaway part's margin)",
        band: [0.0, 2.0],
        note: None,
    },
];

/// A thesis figure next to the twin's value, as written to `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Figure {
    /// Key (see [`FIGURES`]).
    pub key: String,
    /// What it is.
    pub label: String,
    /// The thesis band `[lo, hi]`.
    pub thesis: [f64; 2],
    /// The twin's value (the mean over trials).
    pub twin: f64,
    /// Whether the twin's value lies in the band.
    pub within: bool,
    /// Why the twin may differ, when the thesis is inconsistent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl ThesisFigure {
    /// The figure with the twin's value.
    pub fn with_twin(&self, twin: f64) -> Figure {
        Figure {
            key: self.key.into(),
            label: self.label.into(),
            thesis: self.band,
            twin,
            within: twin >= self.band[0] && twin <= self.band[1],
            note: self.note.map(str::to_owned),
        }
    }
}
