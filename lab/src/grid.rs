//! The robot-registration point grid of thesis §7: an n_x×n_y×n_z grid filling a cuboid,
//! split into sub-volumes that are visited one after the other, the points of each in a
//! seeded random order (short paths, no order bias).

use crate::error::{LabError, Result};
use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand::seq::SliceRandom;

/// One grid point in visiting order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridPoint {
    /// Grid indices (i, j, k) along x, y, z.
    pub index: [usize; 3],
    /// Sub-volume number, in visiting order.
    pub subvolume: usize,
    /// Position relative to the cuboid's centre (mm).
    pub offset: Vector3<f64>,
}

/// `n` evenly spaced values from −len/2 to +len/2 (the centre alone when n = 1).
fn axis(n: usize, len: f64) -> Vec<f64> {
    if n == 1 {
        return vec![0.0];
    }
    (0..n)
        .map(|i| -0.5 * len + len * i as f64 / (n - 1) as f64)
        .collect()
}

/// The largest grid a scenario may ask for (100× the thesis' 12³ = 1 728 points), checked
/// before anything is allocated.
pub const MAX_GRID_POINTS: usize = 172_800;

/// The grid `counts` over a cuboid of `size_mm`, split into `blocks` sub-volumes per axis
/// (each count divisible by its block count), in visiting order: sub-volumes in x-major
/// order, points shuffled inside each with `rng`.
pub fn visiting_order<R: Rng>(
    counts: [usize; 3],
    size_mm: [f64; 3],
    blocks: [usize; 3],
    rng: &mut R,
) -> Result<Vec<GridPoint>> {
    for a in 0..3 {
        if counts[a] == 0 || blocks[a] == 0 || !counts[a].is_multiple_of(blocks[a]) {
            return Err(LabError::invalid(
                "grid",
                format!(
                    "axis {a}: {} points cannot be split into {} sub-volumes",
                    counts[a], blocks[a]
                ),
            ));
        }
        if !navtwin_core::finite::is_non_negative(size_mm[a]) {
            return Err(LabError::invalid(
                "grid",
                "cuboid size must be finite and ≥ 0",
            ));
        }
    }
    let total = counts
        .iter()
        .try_fold(1usize, |acc, &c| acc.checked_mul(c))
        .filter(|&n| n <= MAX_GRID_POINTS);
    if total.is_none() {
        return Err(LabError::invalid(
            "grid",
            format!("{counts:?} is more than {MAX_GRID_POINTS} grid points"),
        ));
    }
    let ax: Vec<Vec<f64>> = (0..3).map(|a| axis(counts[a], size_mm[a])).collect();
    let per = [
        counts[0] / blocks[0],
        counts[1] / blocks[1],
        counts[2] / blocks[2],
    ];
    let mut out = Vec::with_capacity(counts.iter().product());
    let mut sub = 0;
    for bx in 0..blocks[0] {
        for by in 0..blocks[1] {
            for bz in 0..blocks[2] {
                let mut pts = Vec::with_capacity(per.iter().product());
                for i in bx * per[0]..(bx + 1) * per[0] {
                    for j in by * per[1]..(by + 1) * per[1] {
                        for k in bz * per[2]..(bz + 1) * per[2] {
                            pts.push(GridPoint {
                                index: [i, j, k],
                                subvolume: sub,
                                offset: Vector3::new(ax[0][i], ax[1][j], ax[2][k]),
                            });
                        }
                    }
                }
                pts.shuffle(rng);
                out.extend(pts);
                sub += 1;
            }
        }
    }
    Ok(out)
}

/// The point at `centre + offset`.
pub fn at(centre: &Point3<f64>, p: &GridPoint) -> Point3<f64> {
    centre + p.offset
}

#[cfg(test)]
mod tests {
    use super::*;
    use navtwin_core::seeded::SeededRng;
    use rand::SeedableRng;

    #[test]
    fn thesis_grid_visits_every_point_once_by_subvolume() {
        let mut rng = SeededRng::seed_from_u64(1);
        let g = visiting_order([12, 12, 12], [219.2, 144.8, 232.0], [3, 3, 4], &mut rng).unwrap();
        assert_eq!(g.len(), 1728);
        let mut seen = std::collections::HashSet::new();
        for p in &g {
            assert!(seen.insert(p.index));
        }
        // Sub-volumes come one after the other, 48 points each.
        for (n, p) in g.iter().enumerate() {
            assert_eq!(p.subvolume, n / 48);
        }
        let xs: Vec<f64> = g.iter().map(|p| p.offset.x).collect();
        let max = xs.iter().cloned().fold(f64::MIN, f64::max);
        assert!((max - 109.6).abs() < 1e-9);
        assert!(visiting_order([12, 12, 12], [1.0; 3], [5, 3, 4], &mut rng).is_err());
    }
}
