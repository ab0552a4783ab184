//! The closed loop: the tool's marker as the tracker sees it against where the robot's
//! kinematics put it, `K_T_R · R_T_F(q) · p_F`. The open navigation chain rests on anchors
//! taken once (the reference file, the environment file `R_T_K`); a bumped camera or a moved
//! robot base breaks it silently. Independent sensing of the tool as a safety check is the
//! redundancy principle of Kazanzides et al. 2008 ("Surgical and interventional robotics:
//! core concepts, technology, and design", IEEE Robotics & Automation Magazine 15(2)).
//!
//! Two rules over a window of the residual `measured − predicted` (K, mm), both only while
//! the robot stands still (during a motion the tracker's frame and the robot's reading are
//! taken at different instants, and 10 ms at 250 mm/s is 2.5 mm):
//! - **the band**: the window's mean residual within `band_mm` (the chain is right);
//! - **no change at a standstill**: the window's mean stays where it was when the robot came
//!   to rest, within `change_sigmas` standard errors of the two means' difference and at
//!   least `change_mm` (the chain's static error at this pose cancels; what changes is a
//!   knock, a moved base, a slipped tool). With 10-frame windows the ratio is Student-t with
//!   ~18 degrees of freedom: P(|t₁₈| > 8) = 2.5·10⁻⁷ a frame even when all the noise lies
//!   along one axis.
//!
//! An alarm stays until the process starts again: a knocked camera does not mend itself.

use crate::error::{CoreError, Result};
use crate::finite::{is_non_negative, is_positive};
use nalgebra::{Point3, Vector3};
use std::collections::VecDeque;

/// The settings of a [`ClosedLoop`] (`[safety.closed_loop]` of a live configuration).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClosedLoopSettings {
    /// The largest mean residual the chain may have (mm).
    pub band_mm: f64,
    /// The smallest change of the mean residual at a standstill that is an alarm (mm) …
    pub change_mm: f64,
    /// … and it must exceed this many standard errors of the two means' difference.
    pub change_sigmas: f64,
    /// Frames in the window.
    pub frames: usize,
}

impl Default for ClosedLoopSettings {
    /// A 1 mm band (the sub-millimetre navigation budget: the chain's own error at the tool,
    /// R_T_K's TRE and the tracker's, must stay below it), 0.2 mm and 8 σ of change (module
    /// docs), 10 frames (0.1 s at 100 Hz). Our choices, made before the knock-detection
    /// study ran with this detector.
    fn default() -> Self {
        Self {
            band_mm: 1.0,
            change_mm: 0.2,
            change_sigmas: 8.0,
            frames: 10,
        }
    }
}

impl ClosedLoopSettings {
    /// Refuses settings that would check nothing.
    pub fn validate(&self) -> Result<()> {
        if is_positive(self.band_mm)
            && is_positive(self.change_mm)
            && is_non_negative(self.change_sigmas)
            && self.frames >= 3
        {
            Ok(())
        } else {
            Err(CoreError::InvalidSetting(format!(
                "closed loop: band_mm, change_mm > 0, change_sigmas ≥ 0 and frames ≥ 3 are \
                 needed, got {self:?}"
            )))
        }
    }
}

/// Why the closed loop raised its alarm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopAlarm {
    /// The mean residual is outside the band (mm).
    OutsideBand {
        /// The mean residual's length (mm).
        residual_mm: f64,
    },
    /// The mean residual moved while the robot stood still (mm).
    Changed {
        /// How far it moved (mm).
        change_mm: f64,
        /// What the rule allowed (mm).
        allowed_mm: f64,
    },
}

impl std::fmt::Display for LoopAlarm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::OutsideBand { residual_mm } => write!(
                f,
                "the tracked tool is {residual_mm:.2} mm from K_T_R·FK(q) \
                 (safety.closed_loop.band_mm)"
            ),
            Self::Changed {
                change_mm,
                allowed_mm,
            } => write!(
                f,
                "the tracked tool moved {change_mm:.2} mm from K_T_R·FK(q) while the robot \
                 stood still (allowed {allowed_mm:.2} mm): a camera, the robot base or the \
                 tool moved"
            ),
        }
    }
}

/// What one frame shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopVerdict {
    /// Not yet a full window at this standstill (or the robot moves): nothing checked.
    Warming,
    /// Checked and within both rules: the mean residual (mm).
    Within {
        /// The mean residual's length (mm).
        residual_mm: f64,
    },
    /// The alarm (raised now or before).
    Alarm(LoopAlarm),
}

/// The closed-loop check's state between frames.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoop {
    settings: ClosedLoopSettings,
    window: VecDeque<Vector3<f64>>,
    /// The mean residual when the robot came to rest, and its standard error (mm).
    rest: Option<(Vector3<f64>, f64)>,
    alarm: Option<LoopAlarm>,
}

impl ClosedLoop {
    /// A check with these settings (refused when they would check nothing).
    pub fn new(settings: ClosedLoopSettings) -> Result<Self> {
        settings.validate()?;
        Ok(Self {
            settings,
            window: VecDeque::with_capacity(settings.frames),
            rest: None,
            alarm: None,
        })
    }

    /// One frame: the marker as measured and as predicted (K, mm), and whether the robot
    /// stands still. A moving robot starts a new standstill; a non-finite point is an alarm.
    pub fn observe(
        &mut self,
        measured: &Point3<f64>,
        predicted: &Point3<f64>,
        still: bool,
    ) -> LoopVerdict {
        if let Some(a) = self.alarm {
            return LoopVerdict::Alarm(a);
        }
        let residual = measured - predicted;
        if !residual.iter().all(|v| v.is_finite()) {
            return self.raise(LoopAlarm::OutsideBand {
                residual_mm: f64::INFINITY,
            });
        }
        if !still {
            self.window.clear();
            self.rest = None;
            return LoopVerdict::Warming;
        }
        if self.window.len() == self.settings.frames {
            self.window.pop_front();
        }
        self.window.push_back(residual);
        if self.window.len() < self.settings.frames {
            return LoopVerdict::Warming;
        }
        let (mean, error) = self.mean_and_error();
        if mean.norm() > self.settings.band_mm {
            return self.raise(LoopAlarm::OutsideBand {
                residual_mm: mean.norm(),
            });
        }
        match self.rest {
            None => self.rest = Some((mean, error)),
            Some((rest, rest_error)) => {
                let change_mm = (mean - rest).norm();
                let allowed_mm = self
                    .settings
                    .change_mm
                    .max(self.settings.change_sigmas * rest_error.hypot(error));
                if change_mm > allowed_mm {
                    return self.raise(LoopAlarm::Changed {
                        change_mm,
                        allowed_mm,
                    });
                }
            }
        }
        LoopVerdict::Within {
            residual_mm: mean.norm(),
        }
    }

    /// The alarm raised, if any.
    pub fn alarm(&self) -> Option<LoopAlarm> {
        self.alarm
    }

    fn raise(&mut self, alarm: LoopAlarm) -> LoopVerdict {
        self.alarm = Some(alarm);
        LoopVerdict::Alarm(alarm)
    }

    /// The window's mean residual and its standard error √(tr S / n) (n − 1 degrees of
    /// freedom).
    fn mean_and_error(&self) -> (Vector3<f64>, f64) {
        let n = self.window.len() as f64;
        let mean = self.window.iter().sum::<Vector3<f64>>() / n;
        let scatter = self
            .window
            .iter()
            .map(|r| (r - mean).norm_squared())
            .sum::<f64>()
            / (n - 1.0);
        (mean, (scatter / n).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ±`jitter` mm alternating along x about `offset`.
    fn feed(
        check: &mut ClosedLoop,
        frames: usize,
        offset: Vector3<f64>,
        jitter: f64,
        still: bool,
    ) -> LoopVerdict {
        let mut last = LoopVerdict::Warming;
        for i in 0..frames {
            let sign = if i.is_multiple_of(2) { 1.0 } else { -1.0 };
            let measured = Point3::from(offset + Vector3::new(sign * jitter, 0.0, 0.0));
            last = check.observe(&measured, &Point3::origin(), still);
        }
        last
    }

    #[test]
    fn a_still_chain_passes_and_a_change_at_a_standstill_alarms() {
        let mut c = ClosedLoop::new(ClosedLoopSettings::default()).unwrap();
        let offset = Vector3::new(0.3, 0.2, 0.0);
        assert_eq!(feed(&mut c, 9, offset, 0.05, true), LoopVerdict::Warming);
        let v = feed(&mut c, 500, offset, 0.05, true);
        assert!(
            matches!(v, LoopVerdict::Within { residual_mm } if (residual_mm - 0.36).abs() < 0.01),
            "{v:?}"
        );
        // A 0.3 mm jump (e.g. a knocked camera), well inside the band: the change rule.
        let v = feed(&mut c, 20, offset + Vector3::new(0.0, 0.3, 0.0), 0.05, true);
        assert!(
            matches!(v, LoopVerdict::Alarm(LoopAlarm::Changed { .. })),
            "{v:?}"
        );
        // It stays.
        assert!(matches!(
            feed(&mut c, 5, offset, 0.05, true),
            LoopVerdict::Alarm(_)
        ));
    }

    #[test]
    fn a_new_standstill_takes_its_own_rest_and_the_band_holds_everywhere() {
        let mut c = ClosedLoop::new(ClosedLoopSettings::default()).unwrap();
        feed(&mut c, 50, Vector3::new(0.3, 0.0, 0.0), 0.05, true);
        // The robot moves; at the next pose the chain's static error differs: no alarm.
        assert_eq!(
            feed(&mut c, 30, Vector3::zeros(), 5.0, false),
            LoopVerdict::Warming
        );
        let v = feed(&mut c, 50, Vector3::new(-0.3, 0.0, 0.0), 0.05, true);
        assert!(matches!(v, LoopVerdict::Within { .. }), "{v:?}");
        // Outside the band at a new pose: the band's alarm.
        feed(&mut c, 1, Vector3::zeros(), 0.0, false);
        let v = feed(&mut c, 10, Vector3::new(1.2, 0.0, 0.0), 0.05, true);
        assert!(
            matches!(v, LoopVerdict::Alarm(LoopAlarm::OutsideBand { .. })),
            "{v:?}"
        );
    }

    #[test]
    fn noise_widens_the_change_allowed_and_bad_input_alarms() {
        // 0.5 mm frame jitter: the 10-frame mean's error ~0.17 mm, 8 σ of a difference
        // ~1.9 mm; a 0.3 mm change is noise.
        let mut c = ClosedLoop::new(ClosedLoopSettings::default()).unwrap();
        feed(&mut c, 20, Vector3::zeros(), 0.5, true);
        let v = feed(&mut c, 20, Vector3::new(0.0, 0.3, 0.0), 0.5, true);
        assert!(matches!(v, LoopVerdict::Within { .. }), "{v:?}");
        let v = c.observe(&Point3::new(f64::NAN, 0.0, 0.0), &Point3::origin(), true);
        assert!(matches!(v, LoopVerdict::Alarm(_)));
        let bad = ClosedLoopSettings {
            frames: 2,
            ..ClosedLoopSettings::default()
        };
        assert!(ClosedLoop::new(bad).is_err());
    }
}
