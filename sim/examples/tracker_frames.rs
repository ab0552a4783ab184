//! The tracker bench's frame (sim/benches/tracker.rs: 3 cameras, 2 rigid bodies of 4
//! spheres and a stray marker, moving) as a plain loop, for instruction counts:
//!
//! ```text
//! cargo build --release -p navtwin-sim --example tracker_frames
//! valgrind --tool=callgrind --toggle-collect='*tracker_frames::measure*' \
//!     target/release/examples/tracker_frames [frame|frame_into|lens|touch] WARMUP N [T0_S]
//! ```
//!
//! `WARMUP` frames first (the centroid table renders its radius steps as blobs of new sizes
//! are first looked up; criterion's millions of frames see it complete), then `N` frames,
//! each inside `measure`, the only function callgrind collects: its total over `N` is the
//! per-frame count. Prints a digest of the measured frames' `Debug` text (frame and
//! markers, hashed outside `measure`), so that two builds can be compared to the last bit.
//! `T0_S` starts the scene that many seconds on (criterion's ~650 000 frames reach
//! ~6 500 s of scene time); the rigid bodies are defined at time 0 either way. `touch`
//! holds body B and the stray sphere where they stand at `T0_S` while A moves (a fiducial
//! touch: the pointer moves, the mock-up's marker is still), `frame`'s rig.

// An example: its setup unwraps (clippy.toml covers #[test] only); it prints its digest.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use navtwin_core::TrackerFrame;
use navtwin_core::seeded::SeededRng;
use navtwin_sim::lens_residual::LensResidualParams;
use navtwin_sim::rig::Rig;
use navtwin_sim::rigid_body::RigidBodyDef;
use navtwin_sim::scene::{Sphere, SphereScene};
use navtwin_sim::tracker::{SimTracker, TrackerParams};
use rand::SeedableRng;
use std::hash::{DefaultHasher, Hash, Hasher};

#[path = "../tests/tracker_common/mod.rs"]
mod common;
use common::TwoMarkers;

/// The bench's scene `t0_s` seconds on: its geometry at a later stretch of criterion's run
/// without running the frames before it.
struct Later {
    scene: TwoMarkers,
    t0_s: f64,
    /// `touch`: A's sphere count and the spheres after them (body B, the stray sphere)
    /// as they stand at `t0_s`, held there while A moves: a fiducial touch's still
    /// mock-up marker beside the trembling pointer.
    still: Option<(usize, Vec<Sphere>)>,
}

impl SphereScene for Later {
    fn spheres_at(&self, t_s: f64, out: &mut Vec<Sphere>) {
        let n = out.len();
        self.scene.spheres_at(self.t0_s + t_s, out);
        if let Some((a, still)) = &self.still {
            out.truncate(n + a);
            out.extend_from_slice(still);
        }
    }
}

/// One frame, as criterion's `tracker/frame` (`into`: `tracker/frame_into`) runs it.
#[inline(never)]
fn measure(tracker: &mut SimTracker<Later>, into: bool, out: &mut TrackerFrame) {
    if into {
        tracker.frame_into(out).expect("no drops");
    } else {
        *out = tracker.frame().expect("no drops");
    }
    std::hint::black_box(&*out);
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map_or("frame", String::as_str);
    let warmup: usize = args.get(2).map_or(100_000, |s| s.parse().expect("WARMUP"));
    let n: usize = args.get(3).map_or(1000, |s| s.parse().expect("N"));
    let t0_s: f64 = args.get(4).map_or(0.0, |s| s.parse().expect("T0_S"));
    let model = Rig::lab_default().unwrap();
    let truth = if mode == "lens" {
        let lab = LensResidualParams {
            rms_px: 0.29,
            correlation_px: 45.0,
        };
        model
            .clone()
            .with_lens_residuals(&lab, &mut SeededRng::seed_from_u64(11))
            .expect("valid field")
    } else {
        model.clone()
    };
    let two = TwoMarkers {
        hidden_b: Vec::new(),
        stray: true,
    };
    let still = (mode == "touch").then(|| {
        let a = TwoMarkers::truth(t0_s).0.len();
        let mut all = Vec::new();
        two.spheres_at(t0_s, &mut all);
        (a, all.split_off(a))
    });
    let scene = Later {
        scene: two,
        t0_s,
        still,
    };
    let mut tracker =
        SimTracker::new(scene, &truth, &model, TrackerParams::default(), 7).expect("valid setup");
    let (a, b) = TwoMarkers::truth(0.0);
    for (id, body, pts) in [(1, "A", a), (2, "B", b)] {
        let (def, _) = RigidBodyDef::from_markers(id, body, &pts).expect("4 spheres");
        tracker.define_rigid_body(def).expect("valid body");
    }
    let mut out = tracker.frame().expect("no drops");
    for _ in 0..warmup {
        tracker.frame_into(&mut out).expect("no drops");
    }
    let mut digest = DefaultHasher::new();
    for _ in 0..n {
        measure(&mut tracker, mode == "frame_into", &mut out);
        format!("{out:?} {:?}", tracker.last_markers()).hash(&mut digest);
    }
    println!(
        "{mode} warmup {warmup} frames {n} t0 {t0_s} s digest {:016x}",
        digest.finish()
    );
}
