//! The reference mock-up (thesis §6.1, Table 6.1) and its earlier prototypes: fiducials in
//! M, the CNC tolerance as a seeded per-fiducial draw, the marker Mi at its mount, a
//! triangle mesh and parry3d collision cuboids. Printed-tower deflection: Euler–Bernoulli
//! cantilever, δ = F·L³ / (3·E·I) (Timoshenko & Gere, "Mechanics of Materials").
//!
//! **Frame M.** Origin at the block corner where the X and Y ranks start, on the plane of
//! the groove floor; X and Y along the block edges (rank r at 5 + 18·(r − 1) mm), Z up.
//! The towers were milled out of the block's top 30 mm and then cut down to their heights
//! (thesis: 30 mm deep grooves, then "adjusting tower heights" to integers 1–30), so a
//! table height is the tower's height above the groove floor and a fiducial (centre of the
//! tower top) is at z = height. The 70 mm block thus spans z ∈ [−40, 0] below the floor.

use crate::tools::MarkerLayout;
use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::Pose;
use navtwin_core::seeded::SeededRng;
use rand::{RngExt, SeedableRng};

/// Tower heights of Table 6.1 (mm), `HEIGHTS_MM[x_rank − 1][y_rank − 1]`, and the tower
/// centres along X and Y (mm): one table, kept in core.
pub use navtwin_core::mockup::{TOWER_CENTRES_MM, TOWER_HEIGHTS_MM as HEIGHTS_MM};
/// Tower section (mm).
pub const TOWER_SIDE_MM: f64 = 10.0;
/// Block footprint (mm).
pub const BLOCK_SIDE_MM: f64 = 100.0;
/// Block below the groove floor (mm): 70 mm block minus the 30 mm grooves.
pub const BASE_DEPTH_MM: f64 = 40.0;
/// Depth of the centre-drill mark on each tower top (mm).
pub const MARK_DEPTH_MM: f64 = 0.025;
/// CNC tolerance (mm, Table 6.2).
pub const CNC_TOLERANCE_MM: f64 = 0.001;

/// Which mock-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MockupVariant {
    /// Third prototype: CNC aluminium, 36 towers of Table 6.1.
    CncTowers,
    /// First prototype: 11 × 11 fiducials on each of two faces of a plain block (the top,
    /// z = 0, at 9 mm pitch, and the front side, y = 0, at 9 mm × 3 mm pitch) — all
    /// fiducials on two planes. (The thesis says "on two sides"; which two is our reading.)
    TwoPlaneGrid,
    /// Second prototype: the tower layout 3-D printed; towers bend under the pointer.
    PrintedTowers {
        /// Effective Young's modulus of the print (MPa = N/mm²); PLA ≈ 3500 solid,
        /// lower with partial infill.
        youngs_modulus_mpa: f64,
    },
}

/// An axis-aligned box of the mock-up (in M).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    /// Centre (mm).
    pub center: Point3<f64>,
    /// Half extents (mm).
    pub half_extents: Vector3<f64>,
    /// Tower rank (x, y) 1…6, or None for the base.
    pub tower: Option<(usize, usize)>,
}

/// A triangle mesh (for visualisation), in M.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    /// Vertices (mm).
    pub vertices: Vec<Point3<f64>>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    fn push_box(&mut self, b: &Block) {
        let base = self.vertices.len() as u32;
        for k in 0..8 {
            let s = Vector3::new(
                if k & 1 == 0 { -1.0 } else { 1.0 },
                if k & 2 == 0 { -1.0 } else { 1.0 },
                if k & 4 == 0 { -1.0 } else { 1.0 },
            );
            self.vertices
                .push(b.center + b.half_extents.component_mul(&s));
        }
        const FACES: [[u32; 3]; 12] = [
            [0, 2, 1],
            [1, 2, 3], // z−
            [4, 5, 6],
            [5, 7, 6], // z+
            [0, 1, 4],
            [1, 5, 4], // y−
            [2, 6, 3],
            [3, 6, 7], // y+
            [0, 4, 2],
            [2, 4, 6], // x−
            [1, 3, 5],
            [3, 7, 5], // x+
        ];
        self.triangles.extend(
            FACES
                .iter()
                .map(|f| [base + f[0], base + f[1], base + f[2]]),
        );
    }
}

/// The mock-up: fiducials (nominal and as made), solid blocks, marker and its mount.
#[derive(Debug, Clone, PartialEq)]
pub struct Mockup {
    /// Which prototype.
    pub variant: MockupVariant,
    /// Fiducials in M as designed (mm). CNC order: x rank major, then y rank.
    pub nominal: Vec<Point3<f64>>,
    /// Fiducials in M as manufactured (nominal + the tolerance draw).
    pub fiducials: Vec<Point3<f64>>,
    /// Solids in M (base first, then the towers).
    pub blocks: Vec<Block>,
    /// The mock-up's marker Mi.
    pub marker: MarkerLayout,
    /// `M_T_Mi`: the marker's mount on the block.
    pub m_t_mi: Pose,
}

impl Mockup {
    /// A mock-up of `variant` with manufacturing error drawn from `seed`: each fiducial
    /// coordinate off by a uniform draw in ±`tolerance_mm` (0.001 mm for the CNC part).
    pub fn new(variant: MockupVariant, tolerance_mm: f64, seed: u64) -> Self {
        let mut blocks = vec![Block {
            center: Point3::new(
                BLOCK_SIDE_MM / 2.0,
                BLOCK_SIDE_MM / 2.0,
                -BASE_DEPTH_MM / 2.0,
            ),
            half_extents: Vector3::new(
                BLOCK_SIDE_MM / 2.0,
                BLOCK_SIDE_MM / 2.0,
                BASE_DEPTH_MM / 2.0,
            ),
            tower: None,
        }];
        let nominal: Vec<Point3<f64>> = match variant {
            MockupVariant::CncTowers | MockupVariant::PrintedTowers { .. } => {
                let mut f = Vec::with_capacity(36);
                for (xr, row) in HEIGHTS_MM.iter().enumerate() {
                    for (yr, &h) in row.iter().enumerate() {
                        let (x, y) = (TOWER_CENTRES_MM[xr], TOWER_CENTRES_MM[yr]);
                        f.push(Point3::new(x, y, h));
                        blocks.push(Block {
                            center: Point3::new(x, y, h / 2.0),
                            half_extents: Vector3::new(
                                TOWER_SIDE_MM / 2.0,
                                TOWER_SIDE_MM / 2.0,
                                h / 2.0,
                            ),
                            tower: Some((xr + 1, yr + 1)),
                        });
                    }
                }
                f
            }
            MockupVariant::TwoPlaneGrid => {
                let pitch = 9.0;
                let mut f = Vec::with_capacity(242);
                for i in 0..11 {
                    for j in 0..11 {
                        let (a, b) = (5.0 + pitch * i as f64, 5.0 + pitch * j as f64);
                        f.push(Point3::new(a, b, 0.0));
                    }
                }
                for i in 0..11 {
                    for j in 0..11 {
                        let (a, b) = (5.0 + pitch * i as f64, -5.0 - 3.0 * j as f64);
                        f.push(Point3::new(a, 0.0, b));
                    }
                }
                f
            }
        };
        let mut rng = SeededRng::seed_from_u64(seed);
        let tol = tolerance_mm.abs();
        let fiducials = nominal
            .iter()
            .map(|p| p + Vector3::from_fn(|_, _| tol * (2.0 * rng.random::<f64>() - 1.0)))
            .collect();
        // Mi on a post beside the block at −X, tilted 20° towards −X so the cameras above
        // and in front see it well.
        let m_t_mi = Pose::from_parts(
            Rotation3::from_axis_angle(&Vector3::y_axis(), -20f64.to_radians()),
            Vector3::new(-70.0, 50.0, 20.0),
        );
        Self {
            variant,
            nominal,
            fiducials,
            blocks,
            marker: MarkerLayout::mockup(),
            m_t_mi,
        }
    }

    /// The third prototype with the CNC tolerance drawn from `seed`.
    pub fn cnc(seed: u64) -> Self {
        Self::new(MockupVariant::CncTowers, CNC_TOLERANCE_MM, seed)
    }

    /// The mesh of all blocks (M, mm).
    pub fn mesh(&self) -> TriMesh {
        let mut m = TriMesh::default();
        for b in &self.blocks {
            m.push_box(b);
        }
        m
    }

    /// Distance (mm) of a point in M from the nearest of the mock-up's blocks: 0 inside
    /// one, infinite for a mock-up without blocks.
    pub fn distance_mm(&self, p_m: &Point3<f64>) -> f64 {
        self.blocks
            .iter()
            .map(|b| {
                let d = (p_m - b.center).abs() - b.half_extents;
                d.map(|v| v.max(0.0)).norm()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Where fiducial `i` is while a pointer pushes on it with `force_n` (N, in M): the
    /// printed towers bend as cantilevers (lateral load at the top, L = tower height);
    /// the CNC aluminium towers and the two-plane grid do not move measurably (an aluminium
    /// tower bends < 0.1 µm/N). None when `i` is out of range.
    pub fn fiducial_under_load(&self, i: usize, force_n: &Vector3<f64>) -> Option<Point3<f64>> {
        let p = *self.fiducials.get(i)?;
        let MockupVariant::PrintedTowers { youngs_modulus_mpa } = self.variant else {
            return Some(p);
        };
        let length = self.nominal[i].z.max(0.0);
        let inertia = TOWER_SIDE_MM.powi(4) / 12.0;
        let compliance = length.powi(3) / (3.0 * youngs_modulus_mpa.max(1e-9) * inertia);
        Some(p + Vector3::new(force_n.x, force_n.y, 0.0) * compliance)
    }
}
