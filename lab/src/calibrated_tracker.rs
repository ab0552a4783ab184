//! The simulated optical tracker of a trial: the true rig, the wand calibration the
//! software believes (or a perfect or knocked one), and single-marker measurement (§7).

use crate::error::{LabError, Result};
pub use crate::params::CalibrationState;
use crate::params::ErrorParams;
use crate::seeds::stage_seed;
use nalgebra::Point3;
use navtwin_core::sampling::{PointSample, lone_marker, summarize_kept};
use navtwin_core::{Pose, TrackerFrame};
use navtwin_sim::rig::{Rig, lab_lenses};
use navtwin_sim::scene::{Sphere, SphereScene, StaticScene};
use navtwin_sim::tracker::{SimTracker, TrackerParams};
use navtwin_sim::wand_calibration::{Calibration, WandingParams, wand_calibrate};

/// The 36 fiducials of the CNC mock-up in M as designed (core's Table 6.1 layout).
pub fn mockup_fiducials_m() -> Vec<Point3<f64>> {
    navtwin_core::mockup::fiducials()
}

/// The simulated optical tracker of a trial: where the cameras really are (W) and what
/// the software believes (K), with the tracker settings.
#[derive(Debug, Clone)]
pub struct CalibratedTracker {
    /// The cameras as they stand (W).
    pub truth: Rig,
    /// The cameras as the calibration has them (K).
    pub calibrated: Rig,
    /// `K_T_W`: where the calibration put its frame (identity for a perfect calibration).
    pub k_t_w: Pose,
    /// Tracker settings.
    pub tracker: TrackerParams,
    /// The wand calibration's result (none for a perfect calibration).
    pub calibration: Option<Calibration>,
}

impl CalibratedTracker {
    /// The rig of `params.rig` (the sim's lab lenses, cycled if there are more than three
    /// cameras) in the given calibration state; the wanding draws from `seed`.
    pub fn new(params: &ErrorParams, state: CalibrationState, seed: u64) -> Result<Self> {
        let lenses: Vec<_> = (0..params.rig.cameras.len())
            .map(|i| lab_lenses()[i % 3])
            .collect();
        let truth = Rig::from_layout(&params.rig, &lenses).and_then(|rig| {
            let mut rng = crate::seeds::stage_rng(params.lenses.seed, "lenses/residual");
            rig.with_lens_residuals(&params.lenses.residual, &mut rng)
        })?;
        let (calibrated, k_t_w, report) = match state {
            CalibrationState::Perfect => (truth.clone(), Pose::identity(), None),
            CalibrationState::Wand | CalibrationState::WandThenBumped => {
                let wanding = WandingParams {
                    sensor: params.tracker.sensor,
                    ..params.wand
                };
                let cal = wand_calibrate(&truth, &wanding, stage_seed(seed, "wand"))?;
                (cal.rig.clone(), cal.k_t_w(&truth), Some(cal))
            }
        };
        let truth = if state == CalibrationState::WandThenBumped {
            let b = &params.broken_calibration;
            truth.bumped(b.camera, b.rotation_rad.into(), b.translation_mm.into())?
        } else {
            truth
        };
        crate::observe::notify(|o| o.tracker(&truth, &k_t_w));
        Ok(Self {
            truth,
            calibrated,
            k_t_w,
            tracker: params.tracker,
            calibration: report,
        })
    }

    /// The same calibration with the real cameras knocked afterwards
    /// (`[broken_calibration]`): the software is not told.
    pub fn bumped(&self, b: &crate::params::BrokenCalibrationParams) -> Result<Self> {
        let mut lab = self.clone();
        lab.truth = self
            .truth
            .bumped(b.camera, b.rotation_rad.into(), b.translation_mm.into())?;
        Ok(lab)
    }

    /// A tracker over `scene` with its own seed.
    pub fn tracker<S: SphereScene>(&self, scene: S, seed: u64) -> Result<SimTracker<S>> {
        Ok(SimTracker::new(
            scene,
            &self.truth,
            &self.calibrated,
            self.tracker,
            seed,
        )?)
    }

    /// Measures one sphere standing still at `center_w` as §7 does: `frames` tracker
    /// frames, a frame kept only when exactly one unlabelled marker is seen, the kept
    /// positions averaged (K). `label` names the point's random stream.
    pub fn measure_single_marker(
        &self,
        center_w: Point3<f64>,
        radius_mm: f64,
        frames: usize,
        seed: u64,
        label: &str,
    ) -> Result<PointSample> {
        let scene = StaticScene {
            spheres: vec![Sphere {
                center: center_w,
                radius_mm,
            }],
        };
        let mut tracker = self.tracker(scene, stage_seed(seed, label))?;
        // One frame overwritten in place ([`SimTracker::frame_into`]) and only the kept
        // positions stored: the frames and the sample of a `Vec` of [`SimTracker::frame`]s
        // and `single_marker`, bit for bit, without a frame's allocations (callgrind,
        // examples/still_marker.rs: see the commit).
        let mut frame = TrackerFrame {
            frame_number: 0,
            timestamp_s: 0.0,
            latency_ms: 0.0,
            rigid_bodies: Vec::new(),
            unlabelled: Vec::new(),
        };
        let mut kept = Vec::with_capacity(frames);
        for i in 0..frames {
            tracker.frame_into(&mut frame)?;
            crate::observe::notify(|o| o.tracker_frame(&frame, i == 0));
            kept.extend(lone_marker(&frame));
        }
        summarize_kept(&kept).map_err(|source| LabError::Measure {
            step: label.to_owned(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::{Observer, set_thread_observer};
    use navtwin_core::CoreError;
    use navtwin_core::sampling::summarize;
    use std::sync::{Arc, Mutex};

    /// Every frame the hooks are shown, as `Debug` text (the last bit of each number).
    #[derive(Default)]
    struct Frames(Mutex<Vec<String>>);

    impl Observer for Frames {
        fn tracker_frame(&self, frame: &TrackerFrame, first: bool) {
            self.0.lock().unwrap().push(format!("{first} {frame:?}"));
        }
    }

    /// The measurement as it was before frames were overwritten in place: a `Vec` of
    /// [`SimTracker::frame`]s, then core's `single_marker` as it was (the oracle).
    fn by_kept_frames(
        lab: &CalibratedTracker,
        center_w: Point3<f64>,
        frames: usize,
        seed: u64,
        label: &str,
    ) -> Result<PointSample> {
        let scene = StaticScene {
            spheres: vec![Sphere {
                center: center_w,
                radius_mm: 6.35,
            }],
        };
        let mut tracker = lab.tracker(scene, stage_seed(seed, label))?;
        let recorded = (0..frames)
            .map(|i| {
                let f: TrackerFrame = tracker.frame()?;
                crate::observe::notify(|o| o.tracker_frame(&f, i == 0));
                Ok(f)
            })
            .collect::<Result<Vec<_>>>()?;
        let kept: Vec<Point3<f64>> = recorded
            .iter()
            .filter(|f| f.unlabelled.len() == 1)
            .map(|f| f.unlabelled[0])
            .collect();
        if kept.is_empty() {
            return Err(LabError::Measure {
                step: label.to_owned(),
                source: CoreError::TooFew {
                    what: "frames with exactly one unlabelled marker",
                    needed: 1,
                    got: 0,
                },
            });
        }
        summarize(&kept).map_err(|source| LabError::Measure {
            step: label.to_owned(),
            source,
        })
    }

    /// What one way of measuring reports: the sample (or refusal) and every frame shown.
    fn seen(measure: impl FnOnce() -> Result<PointSample>) -> String {
        let frames = Arc::new(Frames::default());
        set_thread_observer(Some(frames.clone()));
        let sample = measure();
        set_thread_observer(None);
        let shown = frames.0.lock().unwrap().join("\n");
        format!("{sample:?}\n{shown}")
    }

    #[test]
    fn frames_overwritten_in_place_measure_as_a_vec_of_frames() {
        let mut params = ErrorParams::builtin().unwrap();
        let mut cases = 0;
        let mut refused = 0;
        // The shipped tracker; one that drops 30 % of its frames and keeps a point only
        // within 0.02 mm of its rays (the centroid noise alone leaves some frames without
        // one, so that some measurements keep some of their frames).
        let shipped = params.tracker.reconstruction.max_residual_mm;
        for (k, (drops, residual_mm)) in [(0.0, shipped), (0.3, 0.02)].into_iter().enumerate() {
            params.tracker.drop_probability = drops;
            params.tracker.reconstruction.max_residual_mm = residual_mm;
            let lab = CalibratedTracker::new(&params, CalibrationState::Perfect, 5).unwrap();
            // Points of a 1.2 m cube about the rig's target: most in view of all three
            // cameras, some of one or two, some of none (refused), and 0 to 40 frames.
            for i in 0..60usize {
                let c = |j: usize| ((i * 7 + j * 13 + k) % 11) as f64 * 120.0 - 600.0;
                let center = Point3::new(c(0), c(1), c(2));
                let frames = (i * 3) % 41;
                let label = format!("p/{i}");
                let new = seen(|| lab.measure_single_marker(center, 6.35, frames, 9, &label));
                let old = seen(|| by_kept_frames(&lab, center, frames, 9, &label));
                assert_eq!(new, old, "point {i}, tracker {k}");
                cases += 1;
                refused += usize::from(new.starts_with("Err"));
            }
        }
        assert_eq!(cases, 120);
        assert!((10..110).contains(&refused), "{refused} refused");
    }
}
