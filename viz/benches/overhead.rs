//! What logging costs: one typical tracker frame (2 rigid bodies of 4 markers, 1 unlabelled
//! marker, 3 cameras' blob sets and rays) logged to an .rrd file sink, against the disabled
//! recorder; and 1000 such frames including the final flush, which also charges the
//! background encoding and writing threads.

// A bench: its setup unwraps and prints (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use navtwin_core::{Pose, RigidBodyState, TrackerFrame};
use navtwin_viz::{Viz, VizOptions};
use std::hint::black_box;
use std::time::Duration;

fn pose(t: [f64; 3], rpy: [f64; 3]) -> Pose {
    Pose::from(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

fn body(name: &str, id: i32, k_t_b: Pose) -> RigidBodyState {
    let local = [
        [0.0, 0.0, 0.0],
        [50.0, 0.0, 0.0],
        [0.0, 70.0, 0.0],
        [20.0, 30.0, 40.0],
    ];
    RigidBodyState {
        id,
        name: name.to_owned(),
        pose: k_t_b,
        markers: local
            .iter()
            .map(|p| k_t_b.transform_point(&Point3::new(p[0], p[1], p[2])))
            .collect(),
        mean_error_mm: 0.1,
        tracking_valid: true,
    }
}

/// A typical frame and what the cameras saw of it.
struct Typical {
    frame: TrackerFrame,
    cameras: Vec<(String, Pose, Vec<[f64; 2]>)>,
    markers: Vec<Point3<f64>>,
}

fn typical() -> Typical {
    let frame = TrackerFrame {
        frame_number: 0,
        timestamp_s: 0.0,
        latency_ms: 10.0,
        rigid_bodies: vec![
            body("Stylus", 1, pose([100.0, 20.0, 900.0], [0.1, 0.2, 0.3])),
            body("Reference", 2, pose([-50.0, 10.0, 1000.0], [0.0, 0.0, 0.5])),
        ],
        unlabelled: vec![Point3::new(1.0, 2.0, 3.0)],
    };
    let markers: Vec<Point3<f64>> = frame
        .rigid_bodies
        .iter()
        .flat_map(|b| b.markers.iter().copied())
        .chain(frame.unlabelled.iter().copied())
        .collect();
    let cameras = (0..3)
        .map(|i| {
            let blobs = (0..markers.len())
                .map(|j| [100.0 + 40.0 * j as f64, 200.0 + 10.0 * i as f64])
                .collect();
            let angle = f64::from(i) * 2.0;
            (
                format!("cam{i}"),
                pose(
                    [1500.0 * angle.cos(), 1500.0 * angle.sin(), 1200.0],
                    [2.0, 0.0, angle],
                ),
                blobs,
            )
        })
        .collect();
    Typical {
        frame,
        cameras,
        markers,
    }
}

fn log_frame(viz: &mut Viz, t: &Typical, n: u64) {
    viz.set_time(n, n as f64 * 0.01);
    viz.log_tracker_frame(&t.frame).unwrap();
    for (name, world_t_c, blobs) in &t.cameras {
        viz.log_camera_blobs(name, blobs).unwrap();
        viz.log_camera_rays(name, world_t_c, &t.markers).unwrap();
    }
}

fn bench(c: &mut Criterion) {
    let t = typical();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.rrd");

    let mut off = Viz::disabled();
    let mut n = 0u64;
    c.bench_function("frame_disabled", |b| {
        b.iter(|| {
            n += 1;
            log_frame(black_box(&mut off), &t, n)
        })
    });

    let mut on = Viz::new("bench", &VizOptions::save(&path)).unwrap();
    c.bench_function("frame_to_file", |b| {
        b.iter(|| {
            n += 1;
            log_frame(&mut on, &t, n)
        })
    });
    drop(on);

    let decimated = VizOptions {
        every_nth_frame: 10,
        ..VizOptions::save(&path)
    };
    let mut tenth = Viz::new("bench", &decimated).unwrap();
    c.bench_function("frame_to_file_every_10th", |b| {
        b.iter(|| {
            n += 1;
            log_frame(&mut tenth, &t, n)
        })
    });
    drop(tenth);

    c.bench_function("1000_frames_to_file_with_flush", |b| {
        b.iter(|| {
            let mut viz = Viz::new("bench", &VizOptions::save(&path)).unwrap();
            for n in 0..1000 {
                log_frame(&mut viz, &t, n);
            }
            viz.flush().unwrap();
        })
    });
    println!(
        "file after the last 1000 frames: {} bytes",
        std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0)
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
