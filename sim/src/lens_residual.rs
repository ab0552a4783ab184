//! Residual lens distortion: the part of a real lens' image displacement that the
//! Brown–Conrady model of [`crate::camera`] cannot represent, so that no calibration with
//! that model removes it (Tecklenburg, Luhmann & Hastedt 2001, "Camera modelling with
//! image-variant parameters and finite elements", Optical 3-D Measurement Techniques V:
//! the systematic image errors a self-calibration leaves, which correction grids remove).
//!
//! Small moulded lenses such as the V100:R2's 4.5 mm one carry surface-form errors at mid
//! spatial frequencies; each field point passes a different patch of the outer elements, so the
//! image displacement varies smoothly but irregularly across the image. The field here is a
//! Gaussian random field with RMS displacement `rms_px` and a Gaussian correlation of length
//! `correlation_px`, drawn once per lens by spectral synthesis (Shinozuka & Deodatis 1991,
//! "Simulation of stochastic processes by spectral representation", Appl. Mech. Rev.
//! 44(4)): a sum of plane waves whose wave vectors are drawn from the field's spectrum.
//! A still marker meets the same displacement in every frame: averaging does not remove it.
//!
//! The twin's true lens is that sum as a correction grid holds it, the form in which such
//! errors are measured and removed: a bicubic Hermite patch per square cell from the sum's
//! exact value and closed-form ∂/∂x, ∂/∂y and ∂²/∂x∂y at the cell's corners, so C¹ across
//! cells. The cell side follows from the lens' own waves: the interpolation's error bound
//! summed over the waves is at most [`GRID_TOLERANCE_PX`] (10⁻⁴ px), so the grid is the
//! sum to within that wherever it reaches (over 6 lenses of each of 30 fields, ℓ 15–65 px
//! and RMS 0.1–0.8 px, at 10 000 points each, the largest difference was 5.9–7.4·10⁻⁵ px;
//! the lab's 45 px, 0.29 px RMS lenses get cells of 10.7–13.3 px). A scene's spheres cover
//! a small part of the image, so cells are computed in tiles of 8 × 8 on their first lookup
//! (≈ 170 k instructions a tile), and draws of the same waves (a run's lens set, drawn anew
//! from one seed for each tracker) share one grid while among the last 12 fields drawn. The grid covers −64…1344 × −64…1088 px (a 1280 × 1024
//! sensor and a margin; the V100:R2's is 640 × 480); beyond it, and for a field so fine
//! that its grid would need more than 8192 tiles (cells under 1.8 px: ℓ below 7–10 px),
//! the lens is the plane-wave sum itself.

use crate::tracking_error::{TrackingError, check_positive};
use nalgebra::{Point2, Vector2};
use navtwin_core::sincos::sin_cos;
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::sync::{Arc, Mutex, OnceLock};

/// Plane waves a field is synthesised from.
pub const MODES: usize = 24;

/// The most (px) by which a lens' grid may differ from its plane-wave sum, by the
/// interpolation's error bound: 1/300 of the lab's 0.03 px centroid noise.
pub const GRID_TOLERANCE_PX: f64 = 1e-4;

/// The statistics of a lens' residual distortion field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LensResidualParams {
    /// RMS length of the displacement over the image (px); 0 switches it off.
    pub rms_px: f64,
    /// Correlation length of the field (px): the Gaussian correlation falls to e^-½ there.
    pub correlation_px: f64,
}

impl LensResidualParams {
    /// No residual distortion: the lens is exactly Brown–Conrady.
    pub fn none() -> Self {
        Self {
            rms_px: 0.0,
            correlation_px: 1.0,
        }
    }

    /// Refuses a negative or non-finite RMS and a non-positive correlation length.
    pub fn validate(&self) -> Result<(), TrackingError> {
        check_positive("lens residual rms_px", self.rms_px, false)?;
        check_positive("lens residual correlation_px", self.correlation_px, true)
    }
}

impl Default for LensResidualParams {
    fn default() -> Self {
        Self::none()
    }
}

/// One lens' residual distortion field over its image (px → px): its plane waves and their
/// grid (see the module doc). Clones share the field and the grid's computed tiles.
#[derive(Clone, Default)]
pub struct LensResidual {
    /// `None`: no residual distortion.
    field: Option<Arc<Field>>,
}

/// A drawn field: its waves and, unless they are too fine for one, their grid.
struct Field {
    waves: Waves,
    grid: Option<Grid>,
}

/// Fields drawn most recently, at most this many, shared by draws of the same waves.
const RECENT_FIELDS: usize = 12;

/// The last [`RECENT_FIELDS`] fields drawn, so that draws of the same waves share one
/// field: a run draws its lab's lens set anew from one seed for each tracker (every trial,
/// every wand calibration), and the same waves give the same grid, so its tiles are
/// computed once. The wanding example's calibration (600 samples over the whole image)
/// computes 91 tiles of its 3 lenses, 15.3 M instructions, against 5.5 M for all its
/// 5 400 plane-wave sums before the grid.
struct Recent(Mutex<Vec<Arc<Field>>>);

/// The fields [`LensResidual::draw`] shares.
static RECENT: Recent = Recent(Mutex::new(Vec::new()));

impl Recent {
    /// The field of `waves`: a recent one of the same waves, or a new one.
    fn field(&self, waves: Waves) -> Arc<Field> {
        let mut recent = navtwin_core::sync::lock(&self.0);
        let field = match recent.iter().position(|f| f.waves == waves) {
            Some(k) => recent.remove(k),
            None => Arc::new(Field {
                grid: Grid::new(&waves),
                waves,
            }),
        };
        if recent.len() == RECENT_FIELDS {
            recent.remove(0);
        }
        recent.push(field.clone());
        field
    }
}

/// Plane waves `amplitude · cos(k · px + phase)`, stored per component so that the waves'
/// cosines are evaluated side by side.
#[derive(Clone, Copy, PartialEq)]
struct Waves {
    kx: [f64; MODES],
    ky: [f64; MODES],
    phase: [f64; MODES],
    ax: [f64; MODES],
    ay: [f64; MODES],
}

impl LensResidual {
    /// No residual distortion.
    pub const NONE: Self = Self { field: None };

    /// Draws one lens' field with the given statistics.
    pub fn draw<R: Rng + ?Sized>(
        params: &LensResidualParams,
        rng: &mut R,
    ) -> Result<Self, TrackingError> {
        params.validate()?;
        if params.rms_px == 0.0 {
            return Ok(Self::NONE);
        }
        // A Gaussian correlation exp(-r²/2ℓ²) has a Gaussian spectrum with σ = 1/ℓ per axis;
        // with a uniform phase each wave carries E|d|² = a²/2, so a = rms·√(2/N).
        let sigma_k = 1.0 / params.correlation_px;
        let a = params.rms_px * (2.0 / MODES as f64).sqrt();
        let mut gauss = || -> f64 { StandardNormal.sample(&mut *rng) };
        let mut waves = Waves::ZERO;
        for m in 0..MODES {
            let k = Vector2::new(gauss(), gauss()) * sigma_k;
            let direction = Vector2::new(gauss(), gauss());
            let amplitude = direction.try_normalize(1e-12).unwrap_or(Vector2::x()) * a;
            (waves.kx[m], waves.ky[m]) = (k.x, k.y);
            (waves.ax[m], waves.ay[m]) = (amplitude.x, amplitude.y);
        }
        for phase in &mut waves.phase {
            *phase = rng.random::<f64>() * std::f64::consts::TAU;
        }
        Ok(Self {
            field: Some(RECENT.field(waves)),
        })
    }

    /// The field's displacement at a pixel (px): the grid's, or the plane-wave sum where the
    /// grid does not reach.
    pub fn displacement(&self, px: Point2<f64>) -> Vector2<f64> {
        let Some(field) = &self.field else {
            return Vector2::zeros();
        };
        field
            .grid
            .as_ref()
            .and_then(|g| g.displacement(&field.waves, px))
            .unwrap_or_else(|| field.waves.sum(px))
    }

    /// Where the lens really puts a pixel its Brown–Conrady model puts at `px`.
    pub fn apply(&self, px: Point2<f64>) -> Point2<f64> {
        px + self.displacement(px)
    }

    /// The inverse of [`LensResidual::apply`], by fixed-point iteration: each step shrinks
    /// the error by the field's slope (~rms/ℓ ≪ 1), so a few steps reach 10⁻¹² px.
    pub fn remove(&self, px: Point2<f64>) -> Point2<f64> {
        if self.field.is_none() {
            return px;
        }
        let mut q = px - self.displacement(px);
        for _ in 0..8 {
            let next = px - self.displacement(q);
            let step = (next - q).norm();
            q = next;
            if step < 1e-12 {
                break;
            }
        }
        q
    }
}

impl PartialEq for LensResidual {
    /// The same waves (the grid follows from them).
    fn eq(&self, other: &Self) -> bool {
        match (&self.field, &other.field) {
            (None, None) => true,
            (Some(a), Some(b)) => a.waves == b.waves,
            _ => false,
        }
    }
}

impl fmt::Debug for LensResidual {
    /// The waves by name (all 0 and `active` false for none), not the grid, which follows
    /// from them.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (waves, active) = match &self.field {
            Some(field) => (&field.waves, true),
            None => (&Waves::ZERO, false),
        };
        f.debug_struct("LensResidual")
            .field("kx", &waves.kx)
            .field("ky", &waves.ky)
            .field("phase", &waves.phase)
            .field("ax", &waves.ax)
            .field("ay", &waves.ay)
            .field("active", &active)
            .finish()
    }
}

/// A field's value, ∂/∂x, ∂/∂y and ∂²/∂x∂y at a point, each as (u, v) components.
type Jet = [[f64; 2]; 4];

impl Waves {
    /// No waves.
    const ZERO: Self = Self {
        kx: [0.0; MODES],
        ky: [0.0; MODES],
        phase: [0.0; MODES],
        ax: [0.0; MODES],
        ay: [0.0; MODES],
    };

    /// The waves' phases `k · (x, y) + phase` at (x, y) (rad).
    #[inline(always)]
    fn phases(&self, x: f64, y: f64) -> [f64; MODES] {
        std::array::from_fn(|m| self.kx[m] * x + self.ky[m] * y + self.phase[m])
    }

    /// The plane-wave sum at a pixel (px).
    fn sum(&self, px: Point2<f64>) -> Vector2<f64> {
        let (mut s, mut c) = ([0.0; MODES], [0.0; MODES]);
        sin_cos(&self.phases(px.x, px.y), &mut s, &mut c);
        let mut d = Vector2::zeros();
        for (m, c) in c.iter().enumerate() {
            d += Vector2::new(self.ax[m], self.ay[m]) * *c;
        }
        d
    }

    /// The sum and its derivatives at (x, y), in closed form.
    fn jet(&self, x: f64, y: f64) -> Jet {
        let (mut s, mut c) = ([0.0; MODES], [0.0; MODES]);
        sin_cos(&self.phases(x, y), &mut s, &mut c);
        let mut jet = [[0.0; 2]; 4];
        for m in 0..MODES {
            let (kx, ky) = (self.kx[m], self.ky[m]);
            for (k, a) in [self.ax[m], self.ay[m]].into_iter().enumerate() {
                jet[0][k] += a * c[m];
                jet[1][k] -= a * kx * s[m];
                jet[2][k] -= a * ky * s[m];
                jet[3][k] -= a * kx * ky * c[m];
            }
        }
        jet
    }

    /// The bicubic Hermite interpolant's error bound (px) on square cells of side `h`, by
    /// linearity the sum of each wave's: in one dimension |f − Hf| ≤ h⁴/384 · max|f⁗|; the
    /// tensor product adds the x-error of the y-interpolant, whose fourth x-derivative is at
    /// most max|∂x⁴f| + h/4 · max|∂x⁴∂y f| (the Hermite basis' value weights sum to 1, its
    /// slope weights to at most 1/4), or the same with x and y exchanged.
    fn error_bound(&self, h: f64) -> f64 {
        (0..MODES)
            .map(|m| {
                let (kx, ky) = (self.kx[m].abs(), self.ky[m].abs());
                let (kx4, ky4) = (kx.powi(4), ky.powi(4));
                let a = self.ax[m].hypot(self.ay[m]);
                a * h.powi(4) / 384.0 * (kx4 + ky4 + h / 4.0 * (kx4 * ky).min(kx * ky4))
            })
            .sum()
    }

    /// The largest cell side (px, to 1 %, at most [`MAX_CELL_PX`]) whose error bound is
    /// within [`GRID_TOLERANCE_PX`].
    fn cell_px(&self) -> f64 {
        let mut h = (GRID_TOLERANCE_PX / self.error_bound(1.0))
            .powf(0.25)
            .min(MAX_CELL_PX);
        while self.error_bound(h) > GRID_TOLERANCE_PX {
            h *= 0.99;
        }
        h
    }
}

/// One cell's patch in the power basis: the (u, v) coefficients of sⁱtʲ at `4j + i`, for
/// the cell's own coordinates s, t ∈ [0, 1].
type Cell = [[f64; 2]; 16];

/// Cells per side of a tile, the unit in which the grid is computed.
const TILE: usize = 8;
/// Where the grid starts, in both axes (px).
const GRID_ORIGIN_PX: f64 = -64.0;
/// The grid's extent from its origin (px): a 1280 × 1024 sensor with 64 px around it.
const GRID_SIZE_PX: [f64; 2] = [1408.0, 1152.0];
/// Tiles at most (cells of 1.8 px and more); a finer field is summed instead.
const MAX_TILES: usize = 8192;
/// Cells at most this large (px), whatever the bound allows.
const MAX_CELL_PX: f64 = 32.0;

/// A field's correction grid: tiles of cells, each tile computed on its first lookup.
struct Grid {
    step_px: f64,
    inv_step: f64,
    /// Cells per axis (whole tiles), as the bound of the cell coordinates.
    cells: [f64; 2],
    /// Tiles per row.
    tiles_x: usize,
    tiles: Box<[OnceLock<Box<[Cell; TILE * TILE]>>]>,
}

impl Grid {
    /// The grid of `waves`, no tile computed yet; `None` when it would need more than
    /// [`MAX_TILES`] tiles.
    fn new(waves: &Waves) -> Option<Self> {
        let step_px = waves.cell_px();
        let tiles = GRID_SIZE_PX.map(|size| (size / (step_px * TILE as f64)).ceil() as usize);
        if tiles[0].saturating_mul(tiles[1]) > MAX_TILES {
            return None;
        }
        Some(Self {
            step_px,
            inv_step: 1.0 / step_px,
            cells: tiles.map(|n| (n * TILE) as f64),
            tiles_x: tiles[0],
            tiles: (0..tiles[0] * tiles[1]).map(|_| OnceLock::new()).collect(),
        })
    }

    /// The grid's displacement at `px`; `None` outside the grid (and for NaN).
    fn displacement(&self, waves: &Waves, px: Point2<f64>) -> Option<Vector2<f64>> {
        let u = (px.x - GRID_ORIGIN_PX) * self.inv_step;
        let v = (px.y - GRID_ORIGIN_PX) * self.inv_step;
        if !(u >= 0.0 && v >= 0.0 && u < self.cells[0] && v < self.cells[1]) {
            return None;
        }
        // 0 ≤ u, v < 2¹⁶ (at most 8192 tiles): the truncating casts are the floors.
        let (i, j) = (u as u32 as usize, v as u32 as usize);
        let (s, t) = (u - i as f64, v - j as f64);
        let (tx, ty) = (i / TILE, j / TILE);
        let tile = self.tiles[ty * self.tiles_x + tx].get_or_init(|| self.tile(waves, tx, ty));
        let cell = &tile[(j % TILE) * TILE + i % TILE];
        let mut d = [0.0; 2];
        for row in cell.chunks_exact(4).rev() {
            for k in 0..2 {
                let r = ((row[3][k] * s + row[2][k]) * s + row[1][k]) * s + row[0][k];
                d[k] = d[k] * t + r;
            }
        }
        Some(Vector2::new(d[0], d[1]))
    }

    /// Tile (`tx`, `ty`)'s cells, from the sum's jets at their corners.
    fn tile(&self, waves: &Waves, tx: usize, ty: usize) -> Box<[Cell; TILE * TILE]> {
        const NODES: usize = TILE + 1;
        let node_px = |n: usize| GRID_ORIGIN_PX + n as f64 * self.step_px;
        let mut jets = [[[0.0; 2]; 4]; NODES * NODES];
        for (n, jet) in jets.iter_mut().enumerate() {
            let (a, b) = (n % NODES, n / NODES);
            *jet = waves.jet(node_px(tx * TILE + a), node_px(ty * TILE + b));
        }
        let mut cells = Box::new([[[0.0; 2]; 16]; TILE * TILE]);
        for (n, cell) in cells.iter_mut().enumerate() {
            let (a, b) = (n % TILE, n / TILE);
            let corner = |da: usize, db: usize| &jets[(b + db) * NODES + a + da];
            *cell = hermite_patch(
                [[corner(0, 0), corner(0, 1)], [corner(1, 0), corner(1, 1)]],
                self.step_px,
            );
        }
        cells
    }
}

/// The bicubic Hermite patch of a cell of side `h` in the power basis, from the jets at its
/// corners (`corners[x][y]`, x and y 0 or 1): the cubic in s through each y-datum's values
/// and h-scaled slopes along x, then the cubic in t through each power of s.
fn hermite_patch(corners: [[&Jet; 2]; 2], h: f64) -> Cell {
    let mut cell = [[0.0; 2]; 16];
    for k in 0..2 {
        // Datum (a, b): along x value, slope at 0, value, slope at 1 (a), the same along y (b).
        let datum = |a: usize, b: usize| {
            let (dx, dy) = (a & 1, b & 1);
            corners[a / 2][b / 2][dx + 2 * dy][k] * [1.0, h, h * h][dx + dy]
        };
        let in_s: [[f64; 4]; 4] =
            std::array::from_fn(|b| hermite_cubic(std::array::from_fn(|a| datum(a, b))));
        for i in 0..4 {
            let in_t = hermite_cubic(std::array::from_fn(|b| in_s[b][i]));
            for (j, c) in in_t.into_iter().enumerate() {
                cell[4 * j + i][k] = c;
            }
        }
    }
    cell
}

/// The power-basis coefficients of the cubic on [0, 1] with value `p0` and slope `p1` at 0,
/// value `p2` and slope `p3` at 1: p0·H00 + p1·H10 + p2·H01 + p3·H11 with H00 = 1 − 3s² + 2s³,
/// H10 = s − 2s² + s³, H01 = 3s² − 2s³, H11 = s³ − s².
fn hermite_cubic([p0, p1, p2, p3]: [f64; 4]) -> [f64; 4] {
    [
        p0,
        p1,
        3.0 * (p2 - p0) - 2.0 * p1 - p3,
        2.0 * (p0 - p2) + p1 + p3,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use navtwin_core::seeded::SeededRng;
    use rand::{RngExt, SeedableRng};

    fn field(rms_px: f64, correlation_px: f64, seed: u64) -> LensResidual {
        let params = LensResidualParams {
            rms_px,
            correlation_px,
        };
        LensResidual::draw(&params, &mut SeededRng::seed_from_u64(seed)).unwrap()
    }

    /// Sample RMS and the correlation at one length, over the image and many lenses.
    fn statistics(rms_px: f64, ell: f64, lag: f64) -> (f64, f64) {
        let (mut sq, mut cross, mut n) = (0.0, 0.0, 0.0);
        for seed in 0..200 {
            let f = field(rms_px, ell, seed);
            for i in 0..16 {
                for j in 0..12 {
                    let p = Point2::new(20.0 + 40.0 * i as f64, 20.0 + 40.0 * j as f64);
                    let d = f.displacement(p);
                    sq += d.norm_squared();
                    cross += d.dot(&f.displacement(p + Vector2::new(lag, 0.0)));
                    n += 1.0;
                }
            }
        }
        ((sq / n).sqrt(), cross / sq)
    }

    #[test]
    fn the_field_has_the_rms_and_correlation_it_is_drawn_with() {
        let (rms, at_zero) = statistics(0.2, 30.0, 0.0);
        assert!((rms - 0.2).abs() < 0.01, "rms {rms}");
        assert!((at_zero - 1.0).abs() < 1e-12);
        // exp(-½) at one correlation length, exp(-2) at two.
        let (_, at_one) = statistics(0.2, 30.0, 30.0);
        assert!((at_one - (-0.5f64).exp()).abs() < 0.05, "ρ(ℓ) = {at_one}");
        let (_, at_two) = statistics(0.2, 30.0, 60.0);
        assert!((at_two - (-2.0f64).exp()).abs() < 0.05, "ρ(2ℓ) = {at_two}");
    }

    #[test]
    fn remove_inverts_apply_and_none_is_the_identity() {
        let f = field(0.3, 20.0, 7);
        for (u, v) in [(0.0, 0.0), (319.5, 239.5), (600.2, 17.9), (44.4, 470.0)] {
            let p = Point2::new(u, v);
            assert!((f.remove(f.apply(p)) - p).norm() < 1e-9);
            assert_eq!(LensResidual::NONE.apply(p), p);
        }
        assert_eq!(field(0.0, 20.0, 7), LensResidual::NONE);
    }

    /// The lens' own (cos x, sin x) before core's [`sin_cos`] served it and the tremor: the
    /// oracle of the waves' sums and jets.
    fn cos_sin_before(x: f64) -> (f64, f64) {
        const PIO2_1: f64 = 1.5707963267341256;
        const PIO2_2: f64 = 6.077100506303966e-11;
        const PIO2_3: f64 = 2.0222662487959506e-21;
        const ROUNDER: f64 = 6755399441055744.0;
        let t = x * std::f64::consts::FRAC_2_PI + ROUNDER;
        let quadrant = t.to_bits();
        let j = t - ROUNDER;
        let r = ((x - j * PIO2_1) - j * PIO2_2) - j * PIO2_3;
        let z = r * r;
        let sin_r = r + r
            * z
            * (-0.16666666666666632
                + z * (0.00833333333332249
                    + z * (-0.0001984126982985795
                        + z * (2.7557313707070068e-06
                            + z * (-2.5050760253406863e-08 + z * 1.58969099521155e-10)))));
        let cos_r = 1.0 - 0.5 * z
            + z * z
                * (0.0416666666666666
                    + z * (-0.001388888888887411
                        + z * (2.480158728947673e-05
                            + z * (-2.7557314351390663e-07
                                + z * (2.087572321298175e-09 + z * -1.1359647557788195e-11)))));
        let odd = 0u64.wrapping_sub(quadrant & 1);
        let c = (sin_r.to_bits() & odd) | (cos_r.to_bits() & !odd);
        let s = (cos_r.to_bits() & odd) | (sin_r.to_bits() & !odd);
        (
            f64::from_bits(c ^ (((quadrant + 1) & 2) << 62)),
            f64::from_bits(s ^ ((quadrant & 2) << 62)),
        )
    }

    /// [`Waves::sum`] and [`Waves::jet`] as they were computed, wave by wave, with
    /// [`cos_sin_before`].
    fn sum_and_jet_before(w: &Waves, x: f64, y: f64) -> (Vector2<f64>, Jet) {
        let (mut c, mut s) = ([0.0; MODES], [0.0; MODES]);
        for m in 0..MODES {
            (c[m], s[m]) = cos_sin_before(w.kx[m] * x + w.ky[m] * y + w.phase[m]);
        }
        let mut d = Vector2::zeros();
        for (m, c) in c.iter().enumerate() {
            d += Vector2::new(w.ax[m], w.ay[m]) * *c;
        }
        let mut jet = [[0.0; 2]; 4];
        for m in 0..MODES {
            let (kx, ky) = (w.kx[m], w.ky[m]);
            for (k, a) in [w.ax[m], w.ay[m]].into_iter().enumerate() {
                jet[0][k] += a * c[m];
                jet[1][k] -= a * kx * s[m];
                jet[2][k] -= a * ky * s[m];
                jet[3][k] -= a * kx * ky * c[m];
            }
        }
        (d, jet)
    }

    #[test]
    fn the_waves_through_cores_sin_cos_are_the_lens_own_to_the_bit() {
        // Every field the scenario files draw (ℓ 15–65 px, RMS 0.1–0.8 px), at pixels over
        // the grid and far beyond it (the sum's phases to ≈ 10⁴ rad).
        let mut rng = SeededRng::seed_from_u64(20_261_225);
        let mut points = 0;
        for (n, ell) in [15.0, 25.0, 45.0, 65.0].into_iter().enumerate() {
            for (k, rms) in [0.1, 0.29, 0.8].into_iter().enumerate() {
                let w = waves(&field(rms, ell, 6000 + 10 * n as u64 + k as u64));
                for i in 0..20_000 {
                    let span = if i % 10 == 0 { 2e5 } else { 1500.0 };
                    let (x, y) = (
                        span * rng.random::<f64>() - 100.0,
                        span * rng.random::<f64>() - 100.0,
                    );
                    let (d, jet) = sum_and_jet_before(&w, x, y);
                    let bits = |v: &[f64]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(w.sum(Point2::new(x, y)).as_slice()),
                        bits(d.as_slice())
                    );
                    assert_eq!(
                        bits(w.jet(x, y).as_flattened()),
                        bits(jet.as_flattened()),
                        "{x}, {y}"
                    );
                    points += 1;
                }
            }
        }
        assert_eq!(points, 240_000);
    }

    /// The plane-wave sum the grid tabulates.
    fn sum(f: &LensResidual, p: Point2<f64>) -> Vector2<f64> {
        f.field.as_ref().unwrap().waves.sum(p)
    }

    /// The side of the grid's cells (px); `None` for a field too fine for a grid.
    fn cell_px(f: &LensResidual) -> Option<f64> {
        f.field.as_ref().unwrap().grid.as_ref().map(|g| g.step_px)
    }

    #[test]
    fn the_grid_is_the_plane_wave_sum_within_its_tolerance() {
        // The fields the scenario files draw (correlation lengths 15–65 px, RMS 0.2–0.4 px;
        // conditioned_intervals searches 0.1–0.8 px), on lens seeds no other test uses, at
        // points drawn over the 640 × 480 image.
        let mut rng = SeededRng::seed_from_u64(20_261_224);
        for ell in [15.0, 25.0, 35.0, 45.0, 55.0, 65.0] {
            for rms in [0.1, 0.2, 0.29, 0.4, 0.8] {
                let (mut worst, mut cells) = (0.0_f64, (f64::INFINITY, 0.0_f64));
                for seed in 5000..5006 {
                    let f = field(rms, ell, seed);
                    let h = cell_px(&f).unwrap();
                    cells = (cells.0.min(h), cells.1.max(h));
                    for _ in 0..10_000 {
                        let p = Point2::new(
                            rng.random::<f64>() * 640.0 - 0.5,
                            rng.random::<f64>() * 480.0 - 0.5,
                        );
                        worst = worst.max((f.displacement(p) - sum(&f, p)).norm());
                    }
                }
                println!(
                    "ℓ {ell} px, rms {rms} px: cells {:.2}–{:.2} px, largest |Δd| {worst:.2e} px",
                    cells.0, cells.1
                );
                assert!(worst <= GRID_TOLERANCE_PX, "ℓ {ell}, rms {rms}: {worst:e}");
            }
        }
    }

    #[test]
    fn beyond_the_grid_and_for_a_fine_field_the_lens_is_the_sum() {
        let f = field(0.3, 40.0, 9);
        for (u, v) in [
            (-64.5, 100.0),
            (100.0, -70.0),
            (2000.0, 5.0),
            (5.0, 2000.0),
            (3e4, -2e4),
        ] {
            let p = Point2::new(u, v);
            assert_eq!(f.displacement(p), sum(&f, p), "{p}");
        }
        assert!(f.displacement(Point2::new(f64::NAN, 1.0)).x.is_nan());
        let fine = field(0.3, 3.0, 9);
        assert_eq!(cell_px(&fine), None);
        let p = Point2::new(123.4, 321.0);
        assert_eq!(fine.displacement(p), sum(&fine, p));
    }

    #[test]
    fn tiles_do_not_depend_on_the_order_they_are_computed_in() {
        // Two fields of the same waves, each with its own grid.
        let fresh = || {
            let w = waves(&field(0.4, 15.0, 21));
            LensResidual {
                field: Some(Recent(Mutex::new(Vec::new())).field(w)),
            }
        };
        let (a, b) = (fresh(), fresh());
        let points: Vec<_> = (0..400)
            .map(|k| Point2::new((k * 37 % 640) as f64 + 0.3, (k * 53 % 480) as f64 - 0.2))
            .collect();
        let forward: Vec<_> = points.iter().map(|p| a.displacement(*p)).collect();
        let backward: Vec<_> = points.iter().rev().map(|p| b.displacement(*p)).collect();
        assert!(forward.iter().eq(backward.iter().rev()));
        let clone = a.clone();
        assert_eq!(clone.displacement(points[7]), forward[7]);
    }

    /// The waves of a drawn field.
    fn waves(f: &LensResidual) -> Waves {
        f.field.as_ref().unwrap().waves
    }

    #[test]
    fn draws_of_the_same_waves_share_one_field() {
        let recent = Recent(Mutex::new(Vec::new()));
        let w = waves(&field(0.29, 45.0, 31));
        let first = recent.field(w);
        assert!(Arc::ptr_eq(&first, &recent.field(w)));
        assert!(!Arc::ptr_eq(
            &first,
            &recent.field(waves(&field(0.29, 45.0, 32)))
        ));
        // More distinct fields than are kept: the first is made anew, to the same values.
        for seed in 0..RECENT_FIELDS as u64 {
            recent.field(waves(&field(0.29, 45.0, 1000 + seed)));
        }
        let again = recent.field(w);
        assert!(!Arc::ptr_eq(&first, &again));
        let p = Point2::new(321.5, 123.25);
        let d = |f: &Arc<Field>| f.grid.as_ref().unwrap().displacement(&f.waves, p);
        assert_eq!(d(&first), d(&again));
    }

    #[test]
    fn remove_inverts_apply_across_cells_and_tiles() {
        let mut rng = SeededRng::seed_from_u64(5);
        for (rms, ell) in [(0.4, 15.0), (0.29, 45.0), (0.8, 25.0)] {
            let f = field(rms, ell, 77);
            for _ in 0..2000 {
                let p = Point2::new(
                    rng.random::<f64>() * 700.0 - 30.0,
                    rng.random::<f64>() * 540.0 - 30.0,
                );
                assert!((f.remove(f.apply(p)) - p).norm() < 1e-9, "{p}");
            }
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut rng = SeededRng::seed_from_u64(1);
        for (rms_px, correlation_px) in [
            (-0.1, 30.0),
            (f64::NAN, 30.0),
            (0.1, 0.0),
            (0.1, f64::INFINITY),
        ] {
            let p = LensResidualParams {
                rms_px,
                correlation_px,
            };
            assert!(LensResidual::draw(&p, &mut rng).is_err(), "{p:?}");
        }
    }
}
