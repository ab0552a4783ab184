//! Repeated measurement of one point: N samples → mean and spread (the thesis averages 100
//! samples per fiducial, §6; averaging removes white noise, not bias).

use crate::device::TrackerFrame;
use crate::error::{CoreError, Result, ensure_finite};
use crate::registration::centroid;
use nalgebra::{Point3, Vector3};

/// Mean and spread of N samples of one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointSample {
    /// The mean position (mm).
    pub mean: Point3<f64>,
    /// Per-axis standard deviation about the mean, population form (÷N) (mm): 0 for N = 1.
    pub sd: Vector3<f64>,
    /// RMS distance of the samples from the mean (mm): √(sd_x² + sd_y² + sd_z²).
    pub rms_to_mean: f64,
    /// Number of samples N.
    pub n: usize,
}

impl PointSample {
    /// Standard error of the mean position, per axis (mm): sd/√N, i.e. how far the mean
    /// may sit from the samples' expectation under white noise (bias is not included).
    pub fn standard_error(&self) -> Vector3<f64> {
        self.sd / (self.n as f64).sqrt()
    }
}

/// Thesis §7's one-marker rule: of a still sphere's tracker frames, a frame is kept only
/// when exactly one unlabelled marker is seen (a stray reflection or a merged blob drops
/// the frame); the kept positions are summarised. Needs ≥ 1 kept frame.
pub fn single_marker(frames: &[TrackerFrame]) -> Result<PointSample> {
    let kept: Vec<Point3<f64>> = frames.iter().filter_map(lone_marker).collect();
    summarize_kept(&kept)
}

/// The one-marker rule's pick from one frame ([`single_marker`]): its unlabelled marker
/// when it sees exactly one.
pub fn lone_marker(frame: &TrackerFrame) -> Option<Point3<f64>> {
    match frame.unlabelled.as_slice() {
        [p] => Some(*p),
        _ => None,
    }
}

/// [`single_marker`] of the positions [`lone_marker`] kept, frame by frame, for a caller
/// that does not keep its frames: the same sample, the same refusal of none kept.
pub fn summarize_kept(kept: &[Point3<f64>]) -> Result<PointSample> {
    if kept.is_empty() {
        return Err(CoreError::TooFew {
            what: "frames with exactly one unlabelled marker",
            needed: 1,
            got: 0,
        });
    }
    summarize(kept)
}

/// Summarises the samples of one point: needs ≥ 1 finite sample.
pub fn summarize(samples: &[Point3<f64>]) -> Result<PointSample> {
    if samples.is_empty() {
        return Err(CoreError::TooFew {
            what: "samples",
            needed: 1,
            got: 0,
        });
    }
    ensure_finite("samples", samples.iter().flat_map(|p| p.coords.iter()))?;
    let mean = centroid(samples);
    let n = samples.len() as f64;
    let var = samples.iter().fold(Vector3::zeros(), |acc, p| {
        acc + (p - mean).component_mul(&(p - mean))
    }) / n;
    Ok(PointSample {
        mean,
        sd: var.map(f64::sqrt),
        rms_to_mean: var.sum().sqrt(),
        n: samples.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_spread() {
        // x: 1, 3 → mean 2, sd 1; y constant; z: 0, 4 → mean 2, sd 2.
        let s = summarize(&[Point3::new(1.0, 5.0, 0.0), Point3::new(3.0, 5.0, 4.0)]).unwrap();
        assert_eq!(s.mean, Point3::new(2.0, 5.0, 2.0));
        assert!((s.sd - Vector3::new(1.0, 0.0, 2.0)).norm() < 1e-12);
        assert!((s.rms_to_mean - 5f64.sqrt()).abs() < 1e-12);
        assert!((s.standard_error().z - 2.0 / 2f64.sqrt()).abs() < 1e-12);
        let one = summarize(&[Point3::new(1.0, 2.0, 3.0)]).unwrap();
        assert_eq!(one.rms_to_mean, 0.0);
        assert!(matches!(summarize(&[]), Err(CoreError::TooFew { .. })));
        assert!(matches!(
            summarize(&[Point3::new(f64::NAN, 0.0, 0.0)]),
            Err(CoreError::NonFinite { .. })
        ));
    }
}
