//! Shared fixtures of the tracker tests and bench: two 4-sphere markers that meet docs/lab.md's
//! design rules (segments 50–100 mm, pairwise ≥ 5 mm apart; any triangle of one differs
//! from every triangle of the other by ≥ 5 mm in some side) and a scene moving them.

#![allow(dead_code)]

use nalgebra::{Isometry3, Point3, Vector3};
use navtwin_sim::scene::{Sphere, SphereScene};

/// Sphere radius of the markers (mm): 12.7 mm spheres.
pub const RADIUS_MM: f64 = 6.35;

/// Marker A in its design frame (mm); segments 51.0 57.0 67.5 72.6 81.0 99.5.
pub fn marker_a() -> Vec<Point3<f64>> {
    [
        [0.0, 0.0, 0.0],
        [39.0, 48.0, 27.0],
        [7.0, -46.0, 33.0],
        [-30.0, 26.0, 32.0],
    ]
    .map(Point3::from)
    .to_vec()
}

/// Marker B in its design frame (mm); segments 50.6 62.0 67.5 78.4 87.4 94.5.
pub fn marker_b() -> Vec<Point3<f64>> {
    [
        [0.0, 0.0, 0.0],
        [40.0, 39.0, 27.0],
        [33.0, -55.0, 21.0],
        [-30.0, -12.0, 39.0],
    ]
    .map(Point3::from)
    .to_vec()
}

/// Two markers (A near −x, B near +x of the working volume) drifting and turning slowly,
/// plus one stray sphere; `hidden_b` spheres of B are left out (covered by a hand).
#[derive(Debug, Clone)]
pub struct TwoMarkers {
    /// Indices of B's spheres that are not in the scene.
    pub hidden_b: Vec<usize>,
    /// Whether the stray sphere is present.
    pub stray: bool,
}

impl TwoMarkers {
    /// `W_T_A` and `W_T_B` at time t.
    pub fn poses(t_s: f64) -> (Isometry3<f64>, Isometry3<f64>) {
        let a = Isometry3::new(
            Vector3::new(-90.0 + 10.0 * (0.7 * t_s).sin(), 20.0, 30.0),
            Vector3::new(0.2 * t_s.sin(), 0.3, 0.1 * t_s),
        );
        let b = Isometry3::new(
            Vector3::new(90.0, -30.0 + 15.0 * (0.5 * t_s).cos(), 60.0),
            Vector3::new(-0.4, 0.15 * (0.9 * t_s).cos(), 1.0 + 0.2 * t_s),
        );
        (a, b)
    }

    /// The true sphere centres of A and B at time t (W).
    pub fn truth(t_s: f64) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
        let (a, b) = Self::poses(t_s);
        (
            marker_a().iter().map(|p| a * p).collect(),
            marker_b().iter().map(|p| b * p).collect(),
        )
    }
}

impl SphereScene for TwoMarkers {
    fn spheres_at(&self, t_s: f64, out: &mut Vec<Sphere>) {
        let (a, b) = Self::poses(t_s);
        let sphere = |center| Sphere {
            center,
            radius_mm: RADIUS_MM,
        };
        out.extend(marker_a().iter().map(|p| sphere(a * p)));
        out.extend(
            marker_b()
                .iter()
                .enumerate()
                .filter(|(i, _)| !self.hidden_b.contains(i))
                .map(|(_, p)| sphere(b * p)),
        );
        if self.stray {
            out.push(sphere(Point3::new(0.0, -150.0, 110.0)));
        }
    }
}
