//! Watching a tracked body's mean marker error (NatNet's per-body fit residual) for a change
//! — a knocked camera, a marker moved on its body — with a two-sided CUSUM chart (Page 1954,
//! "Continuous inspection schemes") on the error standardised by a baseline learned over the
//! first frames, and an absolute limit.
//!
//! With the reference `k` (σ units) and the decision interval `h` (σ units), a shift of δσ
//! (|δ| > k) is signalled after about (h + 1.166)/(|δ| − k) frames, and an unchanged stream
//! raises a false alarm about once in (e^{2k·b} − 2k·b − 1)/(2k²) frames per side, b = h +
//! 1.166 (Siegmund's approximation, for independent normal errors): ≈ 5·10⁵ frames for the
//! defaults k = 0.5, h = 12, i.e. one false alarm in ~90 minutes of a 100 Hz stream.
//! Once raised, an alarm stays until [`MeanErrorWatch::reset`].

use crate::error::{CoreError, Result};
use crate::finite::{is_non_negative, is_positive};

/// The settings of a [`MeanErrorWatch`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchSettings {
    /// Frames of the baseline (their mean and standard deviation).
    pub baseline_frames: usize,
    /// CUSUM reference value k (in baseline standard deviations).
    pub k_sigma: f64,
    /// CUSUM decision interval h (in baseline standard deviations).
    pub h_sigma: f64,
    /// Smallest standard deviation the baseline is given (mm): a stream steadier than this
    /// is not taken to be that precise.
    pub min_sigma_mm: f64,
    /// A mean error above this is an alarm at once (mm; Motive's own default for losing a
    /// body is larger, NatNet reports up to it).
    pub absolute_max_mm: f64,
}

impl Default for WatchSettings {
    /// 1 s of baseline at 100 Hz, k = 0.5, h = 12 (≈ 5·10⁵ frames between false alarms per
    /// side, module docs), σ at least 5 µm, 1 mm absolute (our choices, made before the
    /// knock-detection study ran; `scenarios/knock_detection.toml` measures them).
    fn default() -> Self {
        Self {
            baseline_frames: 100,
            k_sigma: 0.5,
            h_sigma: 12.0,
            min_sigma_mm: 0.005,
            absolute_max_mm: 1.0,
        }
    }
}

impl WatchSettings {
    /// Refuses settings that cannot watch anything.
    pub fn validate(&self) -> Result<()> {
        let usable = self.baseline_frames >= 2
            && is_non_negative(self.k_sigma)
            && is_positive(self.h_sigma)
            && is_positive(self.min_sigma_mm)
            && is_positive(self.absolute_max_mm);
        if !usable {
            return Err(CoreError::InvalidSetting(format!(
                "mean-error watch: baseline_frames ≥ 2, k ≥ 0 and h, min_sigma_mm, \
                 absolute_max_mm > 0 are needed, got {self:?}"
            )));
        }
        Ok(())
    }
}

/// Why the watch raised its alarm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ErrorAlarm {
    /// The mean error is over the absolute limit (mm).
    OverLimit {
        /// The error (mm).
        mean_error_mm: f64,
    },
    /// The mean error rose above its baseline (the upper CUSUM crossed h).
    Rose {
        /// The baseline (mm).
        baseline_mm: f64,
        /// The error of the frame that crossed (mm).
        mean_error_mm: f64,
    },
    /// The mean error fell below its baseline (a camera dropped out of the fit).
    Fell {
        /// The baseline (mm).
        baseline_mm: f64,
        /// The error of the frame that crossed (mm).
        mean_error_mm: f64,
    },
    /// The error was not a finite, non-negative number.
    Invalid,
}

impl std::fmt::Display for ErrorAlarm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::OverLimit { mean_error_mm } => {
                write!(f, "mean marker error {mean_error_mm:.3} mm over its limit")
            }
            Self::Rose {
                baseline_mm,
                mean_error_mm,
            } => write!(
                f,
                "mean marker error rose from {baseline_mm:.3} mm (now {mean_error_mm:.3} mm)"
            ),
            Self::Fell {
                baseline_mm,
                mean_error_mm,
            } => write!(
                f,
                "mean marker error fell from {baseline_mm:.3} mm (now {mean_error_mm:.3} mm)"
            ),
            Self::Invalid => write!(f, "mean marker error not a number"),
        }
    }
}

/// The watch over one body's mean marker error.
#[derive(Debug, Clone, PartialEq)]
pub struct MeanErrorWatch {
    settings: WatchSettings,
    n: usize,
    sum: f64,
    sum_sq: f64,
    baseline: Option<(f64, f64)>,
    s_hi: f64,
    s_lo: f64,
    alarm: Option<ErrorAlarm>,
}

impl MeanErrorWatch {
    /// A watch that first learns its baseline.
    pub fn new(settings: WatchSettings) -> Result<Self> {
        settings.validate()?;
        Ok(Self::learning(settings))
    }

    /// Forgets the baseline and the alarm (after a recalibration).
    pub fn reset(&mut self) {
        *self = Self::learning(self.settings);
    }

    /// A watch with nothing seen yet (settings already checked).
    fn learning(settings: WatchSettings) -> Self {
        Self {
            settings,
            n: 0,
            sum: 0.0,
            sum_sq: 0.0,
            baseline: None,
            s_hi: 0.0,
            s_lo: 0.0,
            alarm: None,
        }
    }

    /// The baseline (mean, standard deviation, mm) once learned.
    pub fn baseline(&self) -> Option<(f64, f64)> {
        self.baseline
    }

    /// The alarm raised so far, if any.
    pub fn alarm(&self) -> Option<ErrorAlarm> {
        self.alarm
    }

    /// Takes one frame's mean error (mm); returns the alarm once raised.
    pub fn observe(&mut self, mean_error_mm: f64) -> Option<ErrorAlarm> {
        if self.alarm.is_some() {
            return self.alarm;
        }
        let x = mean_error_mm;
        if !is_non_negative(x) {
            self.alarm = Some(ErrorAlarm::Invalid);
            return self.alarm;
        }
        if x > self.settings.absolute_max_mm {
            self.alarm = Some(ErrorAlarm::OverLimit { mean_error_mm: x });
            return self.alarm;
        }
        let Some((mean, sigma)) = self.baseline else {
            self.n += 1;
            self.sum += x;
            self.sum_sq += x * x;
            if self.n >= self.settings.baseline_frames {
                let n = self.n as f64;
                let mean = self.sum / n;
                let var = ((self.sum_sq - n * mean * mean) / (n - 1.0)).max(0.0);
                self.baseline = Some((mean, var.sqrt().max(self.settings.min_sigma_mm)));
            }
            return None;
        };
        let z = (x - mean) / sigma;
        let k = self.settings.k_sigma;
        self.s_hi = (self.s_hi + z - k).max(0.0);
        self.s_lo = (self.s_lo - z - k).max(0.0);
        let h = self.settings.h_sigma;
        if self.s_hi > h {
            self.alarm = Some(ErrorAlarm::Rose {
                baseline_mm: mean,
                mean_error_mm: x,
            });
        } else if self.s_lo > h {
            self.alarm = Some(ErrorAlarm::Fell {
                baseline_mm: mean,
                mean_error_mm: x,
            });
        }
        self.alarm
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded::SeededRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn stream(seed: u64, mean: f64, sd: f64, n: usize) -> Vec<f64> {
        let mut rng = SeededRng::seed_from_u64(seed);
        let d = Normal::new(mean, sd).unwrap();
        (0..n).map(|_| d.sample(&mut rng).max(0.0)).collect()
    }

    fn first_alarm(w: &mut MeanErrorWatch, xs: &[f64]) -> Option<usize> {
        xs.iter().position(|&x| w.observe(x).is_some())
    }

    #[test]
    fn a_steady_stream_raises_no_alarm_and_a_step_does_within_the_predicted_delay() {
        let s = WatchSettings::default();
        // 0.12 ± 0.035 mm: the sim's Reference body at rest (measured, seed 1).
        let mut w = MeanErrorWatch::new(s).unwrap();
        assert_eq!(first_alarm(&mut w, &stream(1, 0.12, 0.035, 20_000)), None);
        let (mean, sigma) = w.baseline().unwrap();
        assert!((mean - 0.12).abs() < 0.01 && (sigma - 0.035).abs() < 0.01);
        // A 2σ rise: (h + 1.166)/(δ − k) ≈ 9 frames expected; allow 3×.
        let mut w = MeanErrorWatch::new(s).unwrap();
        let mut xs = stream(2, 0.12, 0.035, 100);
        xs.extend(stream(3, 0.19, 0.035, 200));
        let at = first_alarm(&mut w, &xs).unwrap();
        assert!((100..127).contains(&at), "alarm at frame {at}");
        assert!(matches!(w.alarm(), Some(ErrorAlarm::Rose { .. })));
        // A fall (a camera dropped from the fit) is an alarm too.
        let mut w = MeanErrorWatch::new(s).unwrap();
        let mut xs = stream(4, 0.12, 0.035, 100);
        xs.extend(stream(5, 0.03, 0.035, 200));
        assert!(first_alarm(&mut w, &xs).is_some());
        assert!(matches!(w.alarm(), Some(ErrorAlarm::Fell { .. })));
    }

    #[test]
    fn bad_values_are_alarms_and_bad_settings_are_refused() {
        let mut w = MeanErrorWatch::new(WatchSettings::default()).unwrap();
        assert_eq!(w.observe(f64::NAN), Some(ErrorAlarm::Invalid));
        assert_eq!(w.observe(0.1), Some(ErrorAlarm::Invalid), "latched");
        w.reset();
        assert_eq!(w.observe(0.1), None);
        assert!(matches!(w.observe(2.0), Some(ErrorAlarm::OverLimit { .. })));
        for bad in [
            WatchSettings {
                baseline_frames: 1,
                ..WatchSettings::default()
            },
            WatchSettings {
                h_sigma: f64::NAN,
                ..WatchSettings::default()
            },
        ] {
            assert!(MeanErrorWatch::new(bad).is_err());
        }
    }
}
