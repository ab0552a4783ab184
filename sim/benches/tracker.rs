//! One full tracker frame: 3 cameras, 2 rigid bodies of 4 spheres, 1 stray marker —
//! project, detect, match, triangulate, label, fit — with Brown–Conrady lenses only and with
//! the lab's residual lens distortion (scenarios/params.toml `[lenses]`) on the true cameras;
//! each also into a kept frame (`SimTracker::frame_into`, no allocation once warm); and
//! §7's single-marker frame: one sphere standing still (73 % of a thesis run's frames),
//! whose noise-free image the tracker keeps from frame to frame.

// A bench: its setup unwraps (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use navtwin_core::seeded::SeededRng;
use navtwin_sim::lens_residual::LensResidualParams;
use navtwin_sim::rig::Rig;
use navtwin_sim::rigid_body::RigidBodyDef;
use navtwin_sim::scene::{Sphere, StaticScene};
use navtwin_sim::tracker::{SimTracker, TrackerParams};
use rand::SeedableRng;
use std::hint::black_box;

#[path = "../tests/tracker_common/mod.rs"]
mod common;
use common::TwoMarkers;

fn frame(c: &mut Criterion) {
    let model = Rig::lab_default().unwrap();
    let lab = LensResidualParams {
        rms_px: 0.29,
        correlation_px: 45.0,
    };
    let lenses = model
        .clone()
        .with_lens_residuals(&lab, &mut SeededRng::seed_from_u64(11))
        .expect("valid field");
    let mut group = c.benchmark_group("tracker");
    for (name, truth) in [("frame", &model), ("frame_lens_residual", &lenses)] {
        let scene = TwoMarkers {
            hidden_b: Vec::new(),
            stray: true,
        };
        // The bench measures the per-frame pipeline; the Brown–Conrady rig stands in for a
        // calibration.
        let mut tracker = SimTracker::new(scene, truth, &model, TrackerParams::default(), 7)
            .expect("valid setup");
        let (a, b) = TwoMarkers::truth(0.0);
        for (id, body, pts) in [(1, "A", a), (2, "B", b)] {
            let (def, _) = RigidBodyDef::from_markers(id, body, &pts).expect("4 spheres");
            tracker.define_rigid_body(def).expect("valid body");
        }
        group.bench_function(name, |bench| {
            bench.iter(|| black_box(tracker.frame().expect("no drops")))
        });
        // The same frame into a frame the caller keeps: no allocation once warm.
        let mut out = tracker.frame().expect("no drops");
        group.bench_function(format!("{name}_into"), |bench| {
            bench.iter(|| {
                tracker.frame_into(&mut out).expect("no drops");
                black_box(&out);
            })
        });
    }
    let still = StaticScene {
        spheres: vec![Sphere {
            center: nalgebra::Point3::new(20.0, -30.0, 40.0),
            radius_mm: 6.35,
        }],
    };
    let mut tracker =
        SimTracker::new(still, &lenses, &model, TrackerParams::default(), 7).expect("valid setup");
    let mut out = tracker.frame().expect("no drops");
    group.bench_function("still_sphere_lens_residual_into", |bench| {
        bench.iter(|| {
            tracker.frame_into(&mut out).expect("no drops");
            black_box(&out);
        })
    });
    group.finish();
}

criterion_group!(benches, frame);
criterion_main!(benches);
