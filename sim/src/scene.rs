//! What the cameras look at: the retro-reflective spheres of the world at an instant.
//!
//! The optical tracker only needs sphere centres and radii; the world (tools, mock-up,
//! robot) or a scenario's script supplies them through [`SphereScene`].

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

/// One passive retro-reflective sphere at one instant, in the simulation's ground-truth
/// world frame W (mm). W is the lab; the tracker frame K is whatever wand calibration makes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sphere {
    /// Centre in W (mm).
    pub center: Point3<f64>,
    /// Radius (mm).
    pub radius_mm: f64,
}

/// Anything that can say where the spheres are at a given simulated time.
pub trait SphereScene {
    /// Appends the spheres present at time `t_s` (seconds of simulated time) to `out`.
    fn spheres_at(&self, t_s: f64, out: &mut Vec<Sphere>);
}

/// A fixed set of spheres that never moves (tests, static calibration targets).
#[derive(Debug, Clone, Default)]
pub struct StaticScene {
    /// The spheres.
    pub spheres: Vec<Sphere>,
}

impl SphereScene for StaticScene {
    fn spheres_at(&self, _t_s: f64, out: &mut Vec<Sphere>) {
        out.extend_from_slice(&self.spheres);
    }
}
