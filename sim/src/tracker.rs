//! The simulated Motive tracker: images a [`SphereScene`] with the *true* rig (W), then
//! reconstructs, labels and fits with the *calibrated* rig (K), like the lab's
//! V100:R2 + OptiHub 2 + Motive 1.7.2 chain (data flow of DESIGN.md). Frames are in K.

use crate::camera::{
    Blob, BlobDetector, CameraView, GridBlob, SensorParams, SphereImages, sphere_bits,
};
use crate::reconstruction::{Marker3, ReconstructionParams, Reconstructor};
use crate::rig::Rig;
use crate::rigid_body::{LabelParams, Labeller, RigidBodyDef};
use crate::scene::{Sphere, SphereScene};
use crate::tracking_error::{TrackingError, check_positive};
use navtwin_core::seeded::SeededRng;
use navtwin_core::{DeviceError, Tracker, TrackerFrame};
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// Frame rates the V100:R2 offers (Hz).
pub const V100R2_FRAME_RATES_HZ: [f64; 3] = [25.0, 50.0, 100.0];

/// Most consecutive dropped frames before `next_frame` reports a timeout.
const MAX_CONSECUTIVE_DROPS: usize = 1000;

/// Every physical and software setting of the simulated tracker (scenario files set them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerParams {
    /// Camera frame rate: 25, 50 or 100 Hz. Default 100 Hz.
    pub frame_rate_hz: f64,
    /// Exposure-to-output latency (ms). Default 10 ms (the V100:R2 spec sheet).
    pub latency_ms: f64,
    /// Probability that a frame is lost on the USB link (0 ≤ p < 1). Default 0.
    pub drop_probability: f64,
    /// Sensor and blob detection.
    pub sensor: SensorParams,
    /// 3-D reconstruction.
    pub reconstruction: ReconstructionParams,
    /// Rigid-body labelling.
    pub labelling: LabelParams,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            frame_rate_hz: 100.0,
            latency_ms: 10.0,
            drop_probability: 0.0,
            sensor: SensorParams::default(),
            reconstruction: ReconstructionParams::default(),
            labelling: LabelParams::default(),
        }
    }
}

impl TrackerParams {
    /// Refuses a frame rate the camera lacks, a negative latency, p ∉ [0, 1), bad sensor values.
    pub fn validate(&self) -> Result<(), TrackingError> {
        if !V100R2_FRAME_RATES_HZ.contains(&self.frame_rate_hz) {
            return Err(TrackingError::InvalidParameter {
                name: "frame_rate_hz",
                reason: format!(
                    "{} Hz; the V100:R2 runs at 25, 50 or 100 Hz",
                    self.frame_rate_hz
                ),
            });
        }
        check_positive("latency_ms", self.latency_ms, false)?;
        if !(0.0..1.0).contains(&self.drop_probability) {
            return Err(TrackingError::InvalidParameter {
                name: "drop_probability",
                reason: format!("{} is not in [0, 1)", self.drop_probability),
            });
        }
        self.sensor.validate()
    }
}

/// A simulated optical tracker over a scene. One seed → bit-identical frames.
#[derive(Debug)]
pub struct SimTracker<S: SphereScene> {
    scene: S,
    truth_views: Vec<CameraView>,
    reconstructor: Reconstructor,
    labeller: Labeller,
    params: TrackerParams,
    detector: BlobDetector,
    rng: SeededRng,
    next_exposure: u64,
    occluders: Vec<Sphere>,
    spheres: Vec<Sphere>,
    /// Each camera's blobs before the noise ([`BlobDetector::grid_blobs`]) of `grid_of`.
    grid: Vec<Vec<GridBlob>>,
    /// The spheres `grid` was imaged from; `None` after the cameras or occluders changed.
    grid_of: Option<Vec<Sphere>>,
    /// Each camera's images of single spheres, reused for the spheres that did not move.
    images: Vec<SphereImages>,
    blobs: Vec<Vec<Blob>>,
    markers: Vec<Marker3>,
}

impl<S: SphereScene> SimTracker<S> {
    /// A tracker whose cameras physically stand as in `truth` (W) and whose software
    /// believes `calibrated` (K, e.g. [`crate::wand_calibration::Calibration::rig`]).
    /// The two rigs must have the same number of cameras.
    pub fn new(
        scene: S,
        truth: &Rig,
        calibrated: &Rig,
        params: TrackerParams,
        seed: u64,
    ) -> Result<Self, TrackingError> {
        params.validate()?;
        if truth.cameras.len() != calibrated.cameras.len() {
            return Err(TrackingError::InvalidParameter {
                name: "calibrated",
                reason: format!(
                    "{} calibrated cameras for {} real ones",
                    calibrated.cameras.len(),
                    truth.cameras.len()
                ),
            });
        }
        Ok(Self {
            scene,
            truth_views: truth.views(),
            reconstructor: Reconstructor::new(calibrated, params.reconstruction)?,
            labeller: Labeller::new(params.labelling)?,
            detector: BlobDetector::new(&params.sensor)?,
            params,
            rng: SeededRng::seed_from_u64(seed),
            next_exposure: 0,
            occluders: Vec::new(),
            spheres: Vec::new(),
            grid: vec![Vec::new(); truth.cameras.len()],
            grid_of: None,
            images: vec![SphereImages::default(); truth.cameras.len()],
            blobs: vec![Vec::new(); truth.cameras.len()],
            markers: Vec::new(),
        })
    }

    /// Defines a rigid body (see [`RigidBodyDef::from_markers`]).
    pub fn define_rigid_body(&mut self, def: RigidBodyDef) -> Result<(), TrackingError> {
        self.labeller.add(def)
    }

    /// Opaque, non-reflective spheres (a hand, a tool's body) that hide markers behind them.
    pub fn set_occluders(&mut self, occluders: Vec<Sphere>) {
        self.occluders = occluders;
        self.grid_of = None;
    }

    /// Moves the real cameras (e.g. [`Rig::bumped`]) without telling the calibration.
    pub fn set_true_rig(&mut self, truth: &Rig) -> Result<(), TrackingError> {
        if truth.cameras.len() != self.truth_views.len() {
            return Err(TrackingError::InvalidParameter {
                name: "truth",
                reason: "the number of cameras changed".into(),
            });
        }
        self.truth_views = truth.views();
        self.grid_of = None;
        self.images.fill(SphereImages::default());
        Ok(())
    }

    /// The scene.
    pub fn scene(&self) -> &S {
        &self.scene
    }

    /// The scene, to move things between frames.
    pub fn scene_mut(&mut self) -> &mut S {
        &mut self.scene
    }

    /// Simulated time of the next exposure (s).
    pub fn next_exposure_s(&self) -> f64 {
        self.next_exposure as f64 / self.params.frame_rate_hz
    }

    /// The 3-D markers of the last frame, with residuals and ray counts (K).
    pub fn last_markers(&self) -> &[Marker3] {
        &self.markers
    }

    /// The settings.
    pub fn params(&self) -> &TrackerParams {
        &self.params
    }

    /// Exposes, reconstructs and labels the next frame that survives the link.
    pub fn frame(&mut self) -> Result<TrackerFrame, TrackingError> {
        let mut frame = TrackerFrame {
            frame_number: 0,
            timestamp_s: 0.0,
            latency_ms: self.params.latency_ms,
            rigid_bodies: Vec::with_capacity(self.labeller.bodies().len()),
            unlabelled: Vec::new(),
        };
        self.frame_into(&mut frame)?;
        Ok(frame)
    }

    /// [`SimTracker::frame`] into a frame the caller keeps: its body states, names and
    /// marker lists are overwritten in place, so a warm loop allocates nothing per frame.
    /// The same draws and the same numbers as [`SimTracker::frame`]. On an error `frame`
    /// is left as it was.
    pub fn frame_into(&mut self, frame: &mut TrackerFrame) -> Result<(), TrackingError> {
        let mut drops = 0;
        while self.params.drop_probability > 0.0
            && self.rng.random::<f64>() < self.params.drop_probability
        {
            self.next_exposure += 1;
            drops += 1;
            if drops >= MAX_CONSECUTIVE_DROPS {
                return Err(TrackingError::TooFew {
                    what: "frames surviving the link",
                    needed: 1,
                    got: 0,
                });
            }
        }
        let k = self.next_exposure;
        self.next_exposure += 1;
        let t_s = k as f64 / self.params.frame_rate_hz;
        self.spheres.clear();
        self.scene.spheres_at(t_s, &mut self.spheres);
        // The image before the noise depends on the spheres alone: while none moved (to
        // the last bit: a still scene, §7's single-marker frames, a robot at rest) the
        // last frame's is this frame's; the noise is drawn anew either way.
        if !self
            .grid_of
            .as_deref()
            .is_some_and(|of| same_bits(of, &self.spheres))
        {
            for ((view, grid), kept) in self
                .truth_views
                .iter()
                .zip(&mut self.grid)
                .zip(&mut self.images)
            {
                grid.clear();
                self.detector
                    .grid_blobs(view, &self.spheres, &self.occluders, kept, grid);
            }
            let of = self.grid_of.get_or_insert_with(Vec::new);
            of.clone_from(&self.spheres);
        }
        for (grid, blobs) in self.grid.iter().zip(&mut self.blobs) {
            blobs.clear();
            self.detector.measure_grid(grid, &mut self.rng, blobs);
        }
        self.reconstructor
            .reconstruct(&self.blobs, &mut self.markers);
        frame.frame_number = k;
        frame.timestamp_s = t_s;
        frame.latency_ms = self.params.latency_ms;
        self.labeller.label(
            &self.markers,
            &mut frame.rigid_bodies,
            &mut frame.unlabelled,
        );
        Ok(())
    }
}

/// True when two sphere lists are the same to the last bit, so that the image (a
/// deterministic function of those bits) of one is the image of the other.
fn same_bits(a: &[Sphere], b: &[Sphere]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| sphere_bits(x) == sphere_bits(y))
}

impl<S: SphereScene> Tracker for SimTracker<S> {
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
        self.frame()
            .map_err(|e| DeviceError::timeout(e.to_string()))
    }

    fn frame_rate_hz(&self) -> f64 {
        self.params.frame_rate_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lens_residual::LensResidualParams;
    use crate::scene::StaticScene;
    use nalgebra::{Point3, Vector3};

    fn still_spheres() -> StaticScene {
        StaticScene {
            spheres: [(0.0, 0.0, 0.0), (-100.0, 60.0, 80.0), (90.0, -70.0, -60.0)]
                .map(|(x, y, z)| Sphere {
                    center: Point3::new(x, y, z),
                    radius_mm: 6.35,
                })
                .to_vec(),
        }
    }

    /// What a frame reports, to the last bit: the frame and its markers.
    fn seen(t: &mut SimTracker<StaticScene>) -> String {
        let frame = t.frame().unwrap();
        format!("{frame:?} {:?}", t.last_markers())
    }

    #[test]
    fn the_kept_image_gives_the_frames_of_an_image_made_anew() {
        let mut rng = SeededRng::seed_from_u64(3);
        let rig = Rig::lab_default()
            .unwrap()
            .with_lens_residuals(&LensResidualParams::default(), &mut rng)
            .unwrap();
        let new = || SimTracker::new(still_spheres(), &rig, &rig, TrackerParams::default(), 8);
        let (mut kept, mut anew) = (new().unwrap(), new().unwrap());
        for i in 0..80 {
            if i == 20 || i == 40 || i >= 60 {
                // The scene moves (one sphere by one ulp at frame 40, by 0.1 mm every frame
                // from 60 on while the other two stand still): both re-image it, the kept
                // tracker only the sphere that moved.
                for t in [&mut kept, &mut anew] {
                    let c = &mut t.scene_mut().spheres[1].center;
                    c.x = match i {
                        20 => c.x + 0.5,
                        40 => f64::from_bits(c.x.to_bits() + 1),
                        _ => c.x + 0.1,
                    };
                }
            }
            anew.grid_of = None;
            anew.images.fill(SphereImages::default());
            assert_eq!(seen(&mut kept), seen(&mut anew), "frame {i}");
        }
        assert!(kept.grid_of.is_some());
    }

    #[test]
    fn occluders_and_a_moved_rig_are_seen_in_the_next_frame() {
        let rig = Rig::lab_default().unwrap();
        let mut t =
            SimTracker::new(still_spheres(), &rig, &rig, TrackerParams::default(), 8).unwrap();
        // The rays of each point of the next frame, fewest first.
        let markers = |t: &mut SimTracker<StaticScene>| {
            t.frame().unwrap();
            let mut m: Vec<_> = t.last_markers().iter().map(|m| m.rays).collect();
            m.sort_unstable();
            m
        };
        assert_eq!(markers(&mut t), [3, 3, 3]);
        // A hand between camera 0 and the sphere at the origin hides it from that camera.
        let cam0 = Point3::from(rig.cameras[0].pose.translation());
        t.set_occluders(vec![Sphere {
            center: cam0 + (Point3::origin() - cam0) * 0.7,
            radius_mm: 15.0,
        }]);
        assert_eq!(markers(&mut t), [2, 3, 3]);
        t.set_occluders(Vec::new());
        assert_eq!(markers(&mut t), [3, 3, 3]);
        // Camera 2 knocked by 0.5° without telling the calibration: its rays miss the
        // points by ~13 mm at 1.5 m, beyond the 5 mm residual, and the points lose them.
        let knocked = rig.bumped(2, Vector3::new(0.0, 0.00873, 0.0), Vector3::zeros());
        t.set_true_rig(&knocked.unwrap()).unwrap();
        assert_eq!(markers(&mut t), [2, 2, 2]);
    }
}
