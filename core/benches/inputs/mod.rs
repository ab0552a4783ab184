//! The core benches' inputs, shared by core/benches/registration.rs, core/examples/solvers.rs
//! and pivot.rs's tests (scripts/perf/peers.py builds the same ones for the Python peers).

use nalgebra::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector3};
use navtwin_core::Pose;

/// A deterministic spread of `n` points in the mock-up's 100×100×70 mm block.
pub fn points(n: usize) -> Vec<Point3<f64>> {
    (0..n)
        .map(|i| {
            let f = i as f64;
            Point3::new((f * 37.3) % 100.0, (f * 61.7) % 100.0, (f * 23.9) % 70.0)
        })
        .collect()
}

/// The rigid transform the registration benches move their points by.
pub fn registration_transform() -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(10.0, -20.0, 30.0),
        Vector3::new(0.3, -0.2, 1.1),
    )
}

/// The pivot bench's 1000 rocking poses: tip (2, −3, 140), pivot 1.2 m away, 0.05 mm wobble.
pub fn pivot_poses() -> Vec<Pose> {
    let tip = Vector3::new(2.0, -3.0, 140.0);
    let pivot = Vector3::new(100.0, 50.0, -1200.0);
    (0..1000)
        .map(|i| {
            let phi = i as f64 * 0.37;
            let axis = Vector3::new(phi.cos(), phi.sin(), 0.0);
            let rot = Rotation3::new(axis * (0.2 + 0.3 * ((i % 7) as f64 / 7.0)));
            let t = pivot - rot * tip
                + Vector3::new((i as f64).sin(), (i as f64 * 1.3).cos(), 0.0) * 0.05;
            Pose::from(Isometry3::from_parts(
                t.into(),
                UnitQuaternion::from_rotation_matrix(&rot),
            ))
        })
        .collect()
}
