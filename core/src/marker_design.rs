//! Rigid-body marker design rules of the thesis (§4, after the NDI/OptiTrack marker design
//! guides): segment lengths within [d_min, d_max], pairwise length differences ≥ Δd_min,
//! markers told apart by their segment lengths and the angles between adjacent segments.

use crate::error::{CoreError, Result, ensure_finite};
use crate::registration::centroid;
use nalgebra::{Point3, Vector3};
use rand::{Rng, RngExt};

/// The design rules (docs/lab.md, Markers and pointer: n = 4, 50–100 mm, Δd_min 5 mm, Δα_min 2°).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerDesignRules {
    /// Spheres per marker n (S = n(n−1)/2 segments).
    pub spheres: usize,
    /// Shortest allowed segment (mm).
    pub d_min: f64,
    /// Longest allowed segment (mm).
    pub d_max: f64,
    /// Least difference between any two segments of one marker (mm); segments of two
    /// markers closer than this are "alike".
    pub delta_d_min: f64,
    /// Least difference of the angle between alike segment pairs of two markers (rad).
    pub delta_alpha_min_rad: f64,
}

impl Default for MarkerDesignRules {
    fn default() -> Self {
        Self {
            spheres: 4,
            d_min: 50.0,
            d_max: 100.0,
            delta_d_min: 5.0,
            delta_alpha_min_rad: 2f64.to_radians(),
        }
    }
}

/// A segment between spheres `i` and `j` (i < j) of one marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// First sphere index.
    pub i: usize,
    /// Second sphere index.
    pub j: usize,
    /// Length (mm).
    pub length: f64,
}

/// All n(n−1)/2 segments of a marker, in (i, j) lexicographic order.
pub fn segments(spheres: &[Point3<f64>]) -> Vec<Segment> {
    let n = spheres.len();
    (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .map(|(i, j)| Segment {
            i,
            j,
            length: (spheres[j] - spheres[i]).norm(),
        })
        .collect()
}

/// A corner of a marker: two segments sharing a sphere and the angle between them there.
/// Three spheres (a triangle) are the least a tracker matches a marker by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// The shared sphere.
    pub apex: usize,
    /// Lengths of the two segments leaving the apex (mm), shorter first.
    pub lengths: [f64; 2],
    /// Angle between them at the apex (rad).
    pub angle_rad: f64,
}

/// Every corner of a marker: n·(n−1)(n−2)/2 of them.
pub fn corners(spheres: &[Point3<f64>]) -> Vec<Corner> {
    let n = spheres.len();
    let mut out = Vec::new();
    for apex in 0..n {
        for a in 0..n {
            for b in a + 1..n {
                if a == apex || b == apex {
                    continue;
                }
                let (u, v) = (spheres[a] - spheres[apex], spheres[b] - spheres[apex]);
                let (lu, lv) = (u.norm(), v.norm());
                let cos = if lu > 0.0 && lv > 0.0 {
                    (u.dot(&v) / (lu * lv)).clamp(-1.0, 1.0)
                } else {
                    1.0
                };
                out.push(Corner {
                    apex,
                    lengths: if lu <= lv { [lu, lv] } else { [lv, lu] },
                    angle_rad: cos.acos(),
                });
            }
        }
    }
    out
}

/// What [`MarkerDesignRules::check_marker`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerReport {
    /// The marker's segments.
    pub segments: Vec<Segment>,
    /// Smallest difference between two segment lengths (mm).
    pub min_length_difference: f64,
    /// Every rule the marker breaks, one sentence each (empty: valid).
    pub violations: Vec<String>,
}

impl MarkerReport {
    /// True when the marker breaks no rule.
    pub fn is_valid(&self) -> bool {
        self.violations.is_empty()
    }
}

/// What [`MarkerDesignRules::check_pair`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct PairReport {
    /// Corner pairs (index into [`corners`] of a, of b) alike in both lengths (within
    /// Δd_min) and angle (within Δα_min): each could be mistaken for the other.
    pub confusable: Vec<(usize, usize)>,
    /// Smallest angle difference among corner pairs alike in length (rad); ∞ if none.
    pub min_angle_difference_rad: f64,
}

impl PairReport {
    /// True when no corner of one marker can be mistaken for a corner of the other.
    pub fn distinguishable(&self) -> bool {
        self.confusable.is_empty()
    }
}

/// Bounds of the generator: the box the spheres are drawn in and the effort spent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignSearch {
    /// Markers wanted, mutually distinguishable.
    pub count: usize,
    /// Sphere positions are drawn uniformly in [0, extent] per axis (mm).
    pub extent_mm: Vector3<f64>,
    /// Candidate markers drawn at most.
    pub max_attempts: usize,
}

impl Default for DesignSearch {
    fn default() -> Self {
        Self {
            count: 4,
            extent_mm: Vector3::new(100.0, 100.0, 30.0),
            max_attempts: 200_000,
        }
    }
}

fn check_points(spheres: &[Point3<f64>]) -> Result<()> {
    ensure_finite(
        "marker spheres",
        spheres.iter().flat_map(|p| p.coords.iter()),
    )
}

impl MarkerDesignRules {
    /// Checks one marker against n, d_min, d_max and Δd_min.
    pub fn check_marker(&self, spheres: &[Point3<f64>]) -> Result<MarkerReport> {
        check_points(spheres)?;
        if spheres.len() < 3 {
            return Err(CoreError::TooFew {
                what: "marker spheres",
                needed: 3,
                got: spheres.len(),
            });
        }
        let segs = segments(spheres);
        let mut violations = Vec::new();
        if spheres.len() != self.spheres {
            violations.push(format!(
                "{} spheres, the rules ask for {}",
                spheres.len(),
                self.spheres
            ));
        }
        for s in &segs {
            if s.length < self.d_min || s.length > self.d_max {
                violations.push(format!(
                    "segment {}-{} is {:.3} mm, outside [{}, {}] mm",
                    s.i, s.j, s.length, self.d_min, self.d_max
                ));
            }
        }
        let mut min_diff = f64::INFINITY;
        for (k, a) in segs.iter().enumerate() {
            for b in &segs[k + 1..] {
                let d = (a.length - b.length).abs();
                min_diff = min_diff.min(d);
                if d < self.delta_d_min {
                    violations.push(format!(
                        "segments {}-{} and {}-{} differ by {:.3} mm < {} mm",
                        a.i, a.j, b.i, b.j, d, self.delta_d_min
                    ));
                }
            }
        }
        Ok(MarkerReport {
            segments: segs,
            min_length_difference: min_diff,
            violations,
        })
    }

    /// Checks two markers for distinguishability: every pair of corners whose segments are
    /// alike within Δd_min must differ in angle by at least Δα_min.
    pub fn check_pair(&self, a: &[Point3<f64>], b: &[Point3<f64>]) -> Result<PairReport> {
        check_points(a)?;
        check_points(b)?;
        for m in [a, b] {
            if m.len() < 3 {
                return Err(CoreError::TooFew {
                    what: "marker spheres",
                    needed: 3,
                    got: m.len(),
                });
            }
        }
        let (ca, cb) = (corners(a), corners(b));
        let mut confusable = Vec::new();
        let mut min_angle = f64::INFINITY;
        for (i, x) in ca.iter().enumerate() {
            for (j, y) in cb.iter().enumerate() {
                let alike = (0..2).all(|k| (x.lengths[k] - y.lengths[k]).abs() < self.delta_d_min);
                if !alike {
                    continue;
                }
                let da = (x.angle_rad - y.angle_rad).abs();
                min_angle = min_angle.min(da);
                if da < self.delta_alpha_min_rad {
                    confusable.push((i, j));
                }
            }
        }
        Ok(PairReport {
            confusable,
            min_angle_difference_rad: min_angle,
        })
    }

    /// Searches for `search.count` valid, mutually distinguishable markers of
    /// `self.spheres` spheres by seeded rejection sampling. Each marker is returned with
    /// its origin at the spheres' centroid (the tracker's rigid-body convention).
    pub fn design<G: Rng + ?Sized>(
        &self,
        search: &DesignSearch,
        rng: &mut G,
    ) -> Result<Vec<Vec<Point3<f64>>>> {
        ensure_finite("extent", search.extent_mm.iter())?;
        if search.extent_mm.iter().any(|e| *e < 0.0) {
            return Err(CoreError::Degenerate("negative extent".into()));
        }
        if self.spheres < 3 {
            return Err(CoreError::TooFew {
                what: "marker spheres",
                needed: 3,
                got: self.spheres,
            });
        }
        let mut found: Vec<Vec<Point3<f64>>> = Vec::new();
        for _ in 0..search.max_attempts {
            if found.len() == search.count {
                break;
            }
            let candidate: Vec<Point3<f64>> = (0..self.spheres)
                .map(|_| Point3::from(search.extent_mm.map(|e| e * rng.random::<f64>())))
                .collect();
            if !self.check_marker(&candidate)?.is_valid() {
                continue;
            }
            let mut ok = true;
            for other in &found {
                if !self.check_pair(&candidate, other)?.distinguishable() {
                    ok = false;
                    break;
                }
            }
            if ok {
                let c = centroid(&candidate);
                found.push(candidate.iter().map(|p| Point3::from(p - c)).collect());
            }
        }
        if found.len() < search.count {
            return Err(CoreError::Refused(format!(
                "found only {} of {} distinguishable markers in {} attempts",
                found.len(),
                search.count,
                search.max_attempts
            )));
        }
        Ok(found)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn good() -> Vec<Point3<f64>> {
        // A 60-80-100 right triangle and a fourth sphere off its plane.
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(60.0, 0.0, 0.0),
            Point3::new(0.0, 80.0, 0.0),
            Point3::new(50.0, 20.0, 45.0),
        ]
    }

    #[test]
    fn hand_checked_marker() {
        let r = MarkerDesignRules::default();
        let rep = r.check_marker(&good()).unwrap();
        let l: Vec<f64> = rep.segments.iter().map(|s| s.length).collect();
        // 0-1 60, 0-2 80, 0-3 √4925 = 70.18, 1-2 100, 1-3 √2525 = 50.25, 2-3 √8125 = 90.14.
        assert!((l[0] - 60.0).abs() < 1e-12 && (l[3] - 100.0).abs() < 1e-12);
        assert!((l[2] - 4925f64.sqrt()).abs() < 1e-12);
        assert!(rep.is_valid(), "{:?}", rep.violations);
        assert!((rep.min_length_difference - (60.0 - 2525f64.sqrt())).abs() < 1e-12);
        // Squeeze a segment: 0-1 at 45 mm breaks d_min.
        let mut bad = good();
        bad[1].x = 45.0;
        let rep = r.check_marker(&bad).unwrap();
        assert!(rep.violations.iter().any(|v| v.contains("0-1")));
        assert!(
            !r.check_marker(&good()[..3]).unwrap().is_valid(),
            "3 spheres where 4 are asked"
        );
    }

    #[test]
    fn a_marker_is_confusable_with_its_rigid_copy() {
        let r = MarkerDesignRules::default();
        let m = good();
        let moved: Vec<_> = m
            .iter()
            .map(|p| Point3::new(-p.y, p.x, p.z) + Vector3::new(5.0, 5.0, 5.0))
            .collect();
        assert!(!r.check_pair(&m, &moved).unwrap().distinguishable());
    }

    #[test]
    fn generator_is_seeded_and_its_markers_pass() {
        let r = MarkerDesignRules::default();
        let search = DesignSearch {
            count: 3,
            ..DesignSearch::default()
        };
        let a = r
            .design(&search, &mut crate::seeded::SeededRng::seed_from_u64(11))
            .unwrap();
        let b = r
            .design(&search, &mut crate::seeded::SeededRng::seed_from_u64(11))
            .unwrap();
        assert_eq!(a, b);
        for (i, m) in a.iter().enumerate() {
            assert!(r.check_marker(m).unwrap().is_valid());
            assert!(centroid(m).coords.norm() < 1e-9);
            for other in &a[i + 1..] {
                assert!(r.check_pair(m, other).unwrap().distinguishable());
            }
        }
        let impossible = DesignSearch {
            extent_mm: Vector3::new(10.0, 10.0, 10.0),
            max_attempts: 100,
            ..search
        };
        assert!(matches!(
            r.design(&impossible, &mut crate::seeded::SeededRng::seed_from_u64(1)),
            Err(CoreError::Refused(_))
        ));
    }
}
