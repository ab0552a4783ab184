//! Rigid bodies as Motive defines and tracks them: defined from ≥ 3 sphere positions
//! (origin at their centroid, axes = K at definition), labelled every frame by matching
//! inter-marker distances (an interpretation-tree search, Grimson & Lozano-Pérez 1987,
//! "Localizing overlapping parts by searching the interpretation tree", IEEE PAMI 9(4)),
//! posed by least squares (navtwin-core's `fit_rigid`, Arun et al. 1987).

use crate::reconstruction::Marker3;
use crate::tracking_error::{TrackingError, check_positive};
use nalgebra::Point3;
use navtwin_core::registration::centroid;
use navtwin_core::{Pose, RigidBodyState, fit_rigid};
use serde::{Deserialize, Serialize};

/// The design rule of docs/lab.md: two segments of one marker differ by at least 5 mm, so a
/// labelling tolerance below half of it can never confuse two segments.
pub const DELTA_D_MIN_MM: f64 = 5.0;

/// Labelling and validity settings (Motive's rigid-body pane).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabelParams {
    /// Largest difference between a measured and a defined inter-marker distance (mm).
    /// Default 2 mm (< Δd_min / 2).
    pub distance_tolerance_mm: f64,
    /// Fewest matched spheres for a pose (≥ 3). Default 3.
    pub min_markers: usize,
    /// Largest mean marker error for a valid pose (mm). Default 2 mm.
    pub max_mean_error_mm: f64,
}

impl Default for LabelParams {
    fn default() -> Self {
        Self {
            distance_tolerance_mm: 2.0,
            min_markers: 3,
            max_mean_error_mm: 2.0,
        }
    }
}

/// A rigid-body definition: its spheres in the body frame (origin at their centroid).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigidBodyDef {
    /// Streaming id.
    pub id: i32,
    /// Name.
    pub name: String,
    /// Sphere centres in the body frame (mm), centroid at the origin.
    pub markers_b: Vec<Point3<f64>>,
}

impl RigidBodyDef {
    /// Defines a body from sphere positions measured in K, as Motive does: origin at the
    /// centroid, axes parallel to K. Returns the definition and `K_T_body` at definition.
    pub fn from_markers(
        id: i32,
        name: impl Into<String>,
        markers_k: &[Point3<f64>],
    ) -> Result<(Self, Pose), TrackingError> {
        if markers_k.len() < 3 {
            return Err(TrackingError::TooFew {
                what: "rigid-body spheres",
                needed: 3,
                got: markers_k.len(),
            });
        }
        if markers_k
            .iter()
            .any(|p| !p.coords.iter().all(|v| v.is_finite()))
        {
            return Err(TrackingError::InvalidParameter {
                name: "markers_k",
                reason: "not finite".into(),
            });
        }
        let c = centroid(markers_k);
        let def = Self {
            id,
            name: name.into(),
            markers_b: markers_k.iter().map(|p| Point3::from(p - c)).collect(),
        };
        Ok((def, Pose::from_translation(c.coords)))
    }
}

/// Labels reconstructed markers as rigid bodies and fits their poses, frame after frame.
/// Keeps its scratch buffers between frames, so a warm frame allocates nothing.
#[derive(Debug, Clone)]
pub struct Labeller {
    bodies: Vec<RigidBodyDef>,
    /// Per body, its defined inter-sphere distances ‖bₖ − bₗ‖ (row-major m × m).
    body_dist: Vec<Vec<f64>>,
    /// Per body, its edges: (k·m + l, ‖bₖ − bₗ‖) for l < k, shortest first.
    body_edges: Vec<Vec<(usize, f64)>>,
    last_pose: Vec<Pose>,
    params: LabelParams,
    dist: Vec<f64>,
    taken: Vec<bool>,
    fixed: Vec<Point3<f64>>,
    moving: Vec<Point3<f64>>,
    search: SearchBuffers,
}

/// The search's reusable state: the partial and the best assignment, and which measured
/// points the partial assignment holds.
#[derive(Debug, Clone, Default)]
struct SearchBuffers {
    current: Vec<Option<usize>>,
    best: Vec<Option<usize>>,
    in_use: Vec<bool>,
    /// For up to 64 measured points: per body edge (k, l < k) and point j not taken, the
    /// bit set of the other points i not taken whose distance to j matches the edge
    /// (`(k·m + l)·n + j`; [`fill_fits`]).
    fits: Vec<u64>,
}

/// A partial assignment of body spheres to measured points during the search.
struct Search<'a> {
    /// The body's inter-sphere distances (m × m).
    body_dist: &'a [f64],
    m: usize,
    dist: &'a [f64],
    n: usize,
    taken: &'a [bool],
    tol: f64,
    min: usize,
    buf: &'a mut SearchBuffers,
    /// Whether `buf.fits` holds this body's bit sets (n ≤ 64).
    masked: bool,
    /// With the bit sets: the points taken by earlier bodies or by this assignment, and
    /// every bit from n on (the points in no labelling, [`fill_fits`]'s complement, hold
    /// them), so that the points free are `!blocked`.
    blocked: u64,
    best_score: (usize, f64),
}

/// The bit set of points 0..n (n ≤ 64; none for n = 0, where a shift would be by 64).
fn low_bits(n: usize) -> u64 {
    u64::MAX.checked_shr(64 - n as u32).unwrap_or(0)
}

/// Fills `fits` (m·m·n, zeroed) for a body of m spheres and n ≤ 64 points: for each body
/// edge (k, l < k; `edges`, as [`Labeller`] keeps them) and each pair of points i ≠ j that
/// are not `blocked`, bits i of entry j and j of entry i when |‖bₖ − bₗ‖ − dᵢⱼ| ≤ tol
/// (`params.distance_tolerance_mm`), the
/// search's own test on the same numbers (the distance matrix is exactly symmetric).
/// Returns the points (a bit set) with at least `params.min_markers` − 1 others whose
/// distance matches some edge: in a labelling of `min_markers` spheres or more every
/// sphere's point has that many, one per other matched sphere, so no other point is in
/// one. A pair farther from every edge's length than the tolerance by a relative 10⁻⁹
/// (10⁷ times the rounding of the difference) and 10⁻⁹ mm is passed over without the
/// edges' tests: it fails each of them.
fn fill_fits(
    edges: &[(usize, f64)],
    dist: &[f64],
    n: usize,
    params: &LabelParams,
    blocked: u64,
    fits: &mut [u64],
) -> u64 {
    let (tol, partners) = (params.distance_tolerance_mm, params.min_markers - 1);
    let (Some(&(_, shortest)), Some(&(_, longest))) = (edges.first(), edges.last()) else {
        return 0;
    };
    let below = (shortest - tol) * (1.0 - 1e-9) - 1e-9;
    let above = (longest + tol) * (1.0 + 1e-9) + 1e-9;
    let mut count = [0u8; 64];
    let mut rest = !blocked & low_bits(n);
    while rest != 0 {
        let j = rest.trailing_zeros() as usize;
        rest &= rest - 1;
        let mut others = rest;
        while others != 0 {
            let i = others.trailing_zeros() as usize;
            others &= others - 1;
            let d_ij = dist[j * n + i];
            if d_ij < below || d_ij > above {
                continue;
            }
            // The rounded difference grows with the edge's length: the edges that match,
            // |‖bₖ − bₗ‖ − dᵢⱼ| ≤ tol, are a run of the sorted ones.
            let mut any = false;
            for &(edge, body_kl) in edges {
                let difference = body_kl - d_ij;
                if difference > tol {
                    break;
                }
                if difference >= -tol {
                    fits[edge * n + j] |= 1u64 << i;
                    fits[edge * n + i] |= 1u64 << j;
                    any = true;
                }
            }
            if any {
                count[i] += 1;
                count[j] += 1;
            }
        }
    }
    (0..n)
        .filter(|&i| usize::from(count[i]) >= partners)
        .fold(0u64, |bits, i| bits | (1u64 << i))
}

impl Search<'_> {
    /// The points i (a bit set) whose distance to point j matches body edge (k, l):
    /// [`fill_fits`]'s entry.
    fn fits(&self, k: usize, l: usize, j: usize) -> u64 {
        self.buf.fits[(k * self.m + l) * self.n + j]
    }

    /// Depth-first over the body's spheres k = 0, 1, …: each is given every free point
    /// whose distances to the points given so far match the definition, or none.
    /// Branch and bound: a branch stops once it can no longer beat the best assignment
    /// (more spheres, or as many with a smaller error); since the error only grows along
    /// a branch, this finds the same assignment as the exhaustive search, ties included.
    fn run(&mut self, k: usize, matched: usize, err: f64) {
        let m = self.m;
        if k == m {
            if matched >= self.min
                && (matched > self.best_score.0
                    || (matched == self.best_score.0 && err < self.best_score.1))
            {
                self.best_score = (matched, err);
                self.buf.best.copy_from_slice(&self.buf.current);
            }
            return;
        }
        let reach = matched + (m - k);
        if reach < self.best_score.0 || (reach == self.best_score.0 && err >= self.best_score.1) {
            return;
        }
        if self.masked {
            // With the bit sets, only the points that fit every assigned sphere are
            // visited, in the same ascending order as the plain loop.
            let mut candidates = !self.blocked;
            for l in 0..k {
                if let Some(j) = self.buf.current[l] {
                    candidates &= self.fits(k, l, j);
                }
            }
            while candidates != 0 {
                let i = candidates.trailing_zeros() as usize;
                candidates &= candidates - 1;
                self.try_point(k, i, matched, err);
            }
        } else {
            for i in 0..self.n {
                if !(self.taken[i] || self.buf.in_use[i]) {
                    self.try_point(k, i, matched, err);
                }
            }
        }
        if matched + (m - k - 1) >= self.min {
            self.run(k + 1, matched, err);
        }
    }

    /// Gives body sphere k point i if its distances to the points given so far match the
    /// definition, and searches on from there.
    fn try_point(&mut self, k: usize, i: usize, matched: usize, err: f64) {
        let m = self.m;
        let row = &self.body_dist[k * m..k * m + k];
        let mut e = 0.0;
        let d_i = &self.dist[i * self.n..(i + 1) * self.n];
        let fits =
            row.iter()
                .zip(&self.buf.current[..k])
                .all(|(&body_kl, current)| match *current {
                    None => true,
                    Some(j) => {
                        let d = body_kl - d_i[j];
                        e += d * d;
                        d.abs() <= self.tol
                    }
                });
        if fits {
            // The bit sets' search marks its points in `blocked`, the plain one in `in_use`.
            self.buf.current[k] = Some(i);
            if self.masked {
                self.blocked |= 1u64 << i;
            } else {
                self.buf.in_use[i] = true;
            }
            self.run(k + 1, matched + 1, err + e);
            if self.masked {
                self.blocked &= !(1u64 << i);
            } else {
                self.buf.in_use[i] = false;
            }
            self.buf.current[k] = None;
        }
    }
}

impl Labeller {
    /// A labeller with no bodies yet.
    pub fn new(params: LabelParams) -> Result<Self, TrackingError> {
        check_positive("distance_tolerance_mm", params.distance_tolerance_mm, true)?;
        check_positive("max_mean_error_mm", params.max_mean_error_mm, true)?;
        if params.min_markers < 3 {
            return Err(TrackingError::InvalidParameter {
                name: "min_markers",
                reason: "a pose needs at least three spheres".into(),
            });
        }
        Ok(Self {
            bodies: Vec::new(),
            body_dist: Vec::new(),
            body_edges: Vec::new(),
            last_pose: Vec::new(),
            params,
            dist: Vec::new(),
            taken: Vec::new(),
            fixed: Vec::new(),
            moving: Vec::new(),
            search: SearchBuffers::default(),
        })
    }

    /// Adds a body; until first seen it is reported invalid at `K_T_body` = identity.
    pub fn add(&mut self, def: RigidBodyDef) -> Result<(), TrackingError> {
        if def.markers_b.len() < self.params.min_markers {
            return Err(TrackingError::TooFew {
                what: "rigid-body spheres",
                needed: self.params.min_markers,
                got: def.markers_b.len(),
            });
        }
        let b = &def.markers_b;
        let body_dist: Vec<f64> = b
            .iter()
            .flat_map(|p| b.iter().map(move |q| (p - q).norm()))
            .collect();
        let m = b.len();
        let mut edges: Vec<(usize, f64)> = (1..m)
            .flat_map(|k| (0..k).map(move |l| k * m + l))
            .map(|edge| (edge, body_dist[edge]))
            .collect();
        edges.sort_by(|a, b| a.1.total_cmp(&b.1));
        self.body_edges.push(edges);
        self.body_dist.push(body_dist);
        self.bodies.push(def);
        self.last_pose.push(Pose::identity());
        Ok(())
    }

    /// The defined bodies.
    pub fn bodies(&self) -> &[RigidBodyDef] {
        &self.bodies
    }

    /// Labels `markers` (K): one state per defined body into `bodies_out`, every marker in
    /// no body into `unlabelled_out` (both overwritten; their storage, and that of the
    /// states' names and marker lists, is reused). An unseen body keeps its last pose
    /// with `tracking_valid = false` and no markers.
    pub fn label(
        &mut self,
        markers: &[Marker3],
        bodies_out: &mut Vec<RigidBodyState>,
        unlabelled_out: &mut Vec<Point3<f64>>,
    ) {
        bodies_out.truncate(self.bodies.len());
        unlabelled_out.clear();
        let n = markers.len();
        if self.bodies.is_empty() {
            // Nothing to label (a single-marker measurement): every marker is unlabelled.
            unlabelled_out.extend(markers.iter().map(|m| m.position));
            return;
        }
        // Symmetric: ‖a − b‖ and ‖b − a‖ are the same number (x − y = −(y − x) exactly).
        self.dist.clear();
        self.dist.resize(n * n, 0.0);
        for (a, ma) in markers.iter().enumerate() {
            for (b, mb) in markers.iter().enumerate().skip(a + 1) {
                let d = (ma.position - mb.position).norm();
                self.dist[a * n + b] = d;
                self.dist[b * n + a] = d;
            }
        }
        self.taken.clear();
        self.taken.resize(n, false);
        self.search.in_use.clear();
        self.search.in_use.resize(n, false);
        for (b, def) in self.bodies.iter().enumerate() {
            let m = def.markers_b.len();
            self.search.current.clear();
            self.search.current.resize(m, None);
            self.search.best.clear();
            self.search.best.resize(m, None);
            let masked = n <= 64;
            let tol = self.params.distance_tolerance_mm;
            let blocked = if masked {
                let taken = self
                    .taken
                    .iter()
                    .enumerate()
                    .fold(0u64, |bits, (i, &t)| bits | (u64::from(t) << i));
                self.search.fits.clear();
                self.search.fits.resize(m * m * n, 0);
                let useful = fill_fits(
                    &self.body_edges[b],
                    &self.dist,
                    n,
                    &self.params,
                    taken,
                    &mut self.search.fits,
                );
                // Points that can be in no labelling are blocked like taken ones: the
                // search visits the same labellings and returns the same one.
                taken | !useful
            } else {
                0
            };
            let mut search = Search {
                masked,
                blocked,
                body_dist: &self.body_dist[b],
                m,
                dist: &self.dist,
                n,
                taken: &self.taken,
                tol,
                min: self.params.min_markers,
                buf: &mut self.search,
                best_score: (0, f64::INFINITY),
            };
            search.run(0, 0, 0.0);
            let best = &self.search.best;
            self.fixed.clear();
            self.moving.clear();
            for (k, i) in best.iter().enumerate() {
                if let Some(i) = *i {
                    self.fixed.push(markers[i].position);
                    self.moving.push(def.markers_b[k]);
                }
            }
            let fitted = if self.fixed.len() >= self.params.min_markers {
                fit_rigid(&self.fixed, &self.moving).ok()
            } else {
                None
            };
            let (mean_error_mm, tracking_valid) = match fitted {
                Some(k_t_b) => {
                    let mean_error_mm = self
                        .fixed
                        .iter()
                        .zip(&self.moving)
                        .map(|(f, m)| (f - k_t_b.transform_point(m)).norm())
                        .sum::<f64>()
                        / self.fixed.len() as f64;
                    let tracking_valid = mean_error_mm <= self.params.max_mean_error_mm;
                    if tracking_valid {
                        self.last_pose[b] = k_t_b;
                        for i in best.iter().flatten() {
                            self.taken[*i] = true;
                        }
                    }
                    (mean_error_mm, tracking_valid)
                }
                None => (0.0, false),
            };
            if bodies_out.len() == b {
                bodies_out.push(RigidBodyState {
                    id: def.id,
                    name: String::new(),
                    pose: Pose::identity(),
                    markers: Vec::new(),
                    mean_error_mm: 0.0,
                    tracking_valid: false,
                });
            }
            let state = &mut bodies_out[b];
            state.id = def.id;
            // The names are kept from frame to frame: comparing is cheaper than copying.
            if state.name != def.name {
                state.name.clone_from(&def.name);
            }
            state.pose = self.last_pose[b];
            state.markers.clear();
            if tracking_valid {
                state.markers.extend_from_slice(&self.fixed);
            }
            state.mean_error_mm = mean_error_mm;
            state.tracking_valid = tracking_valid;
        }
        unlabelled_out.extend(
            markers
                .iter()
                .zip(&self.taken)
                .filter(|(_, t)| !**t)
                .map(|(m, _)| m.position),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector3};

    fn design() -> Vec<Point3<f64>> {
        [
            [0.0, 0.0, 0.0],
            [39.0, 48.0, 27.0],
            [7.0, -46.0, 33.0],
            [-30.0, 26.0, 32.0],
        ]
        .map(Point3::from)
        .to_vec()
    }

    fn marker(p: Point3<f64>) -> Marker3 {
        Marker3 {
            position: p,
            residual_mm: 0.1,
            rays: 3,
        }
    }

    #[test]
    fn labels_shuffled_spheres_among_distractors_and_recovers_the_motion() {
        let (def, k_t_b0) = RigidBodyDef::from_markers(3, "tool", &design()).unwrap();
        let mut labeller = Labeller::new(LabelParams::default()).unwrap();
        labeller.add(def).unwrap();
        let motion = Isometry3::new(
            Vector3::new(30.0, -20.0, 10.0),
            Vector3::new(0.3, -0.5, 1.2),
        );
        let moved: Vec<_> = design().iter().map(|p| motion * p).collect();
        // Shuffled, one sphere missing, two distractors (one 70 mm from a sphere).
        let seen = vec![
            marker(Point3::new(500.0, 0.0, 0.0)),
            marker(moved[3]),
            marker(moved[1]),
            marker(moved[0] + Vector3::new(70.0, 0.0, 0.0)),
            marker(moved[0]),
        ];
        let (mut bodies, mut unlabelled) = (Vec::new(), Vec::new());
        labeller.label(&seen, &mut bodies, &mut unlabelled);
        let b = &bodies[0];
        assert!(b.tracking_valid);
        assert_eq!(b.markers.len(), 3);
        assert_eq!(unlabelled.len(), 2);
        let want = Pose::from(motion) * k_t_b0;
        assert!((want.to_matrix4() - b.pose.to_matrix4()).amax() < 1e-9);
    }

    #[test]
    fn bit_set_and_plain_searches_label_alike() {
        // Up to 64 points the search walks bit sets, beyond it the plain loop: the same
        // body among distractors is labelled and posed identically either way.
        let (def, _) = RigidBodyDef::from_markers(3, "tool", &design()).unwrap();
        let motion = Isometry3::new(Vector3::new(5.0, 7.0, -3.0), Vector3::new(0.2, 0.1, -0.4));
        let body: Vec<_> = design().iter().map(|p| marker(motion * p)).collect();
        let distractor = |i: usize| {
            let f = i as f64;
            marker(Point3::new(
                400.0 + (f * 37.1) % 300.0,
                (f * 53.3) % 280.0,
                (f * 71.9) % 260.0,
            ))
        };
        let run = |extra: usize| {
            let mut labeller = Labeller::new(LabelParams::default()).unwrap();
            labeller.add(def.clone()).unwrap();
            let mut seen: Vec<Marker3> = (0..extra).map(distractor).collect();
            seen.splice(extra / 2..extra / 2, body.iter().copied());
            let (mut bodies, mut unlabelled) = (Vec::new(), Vec::new());
            labeller.label(&seen, &mut bodies, &mut unlabelled);
            (bodies.remove(0), unlabelled.len())
        };
        let (few, left_few) = run(10);
        let (many, left_many) = run(70);
        assert!(few.tracking_valid && many.tracking_valid);
        assert_eq!((left_few, left_many), (10, 70));
        assert_eq!(few.pose, many.pose);
        assert_eq!(few.markers, many.markers);
    }

    #[test]
    fn bit_sets_with_unmatchable_points_blocked_label_as_the_plain_search() {
        // Two bodies, noisy, some spheres hidden, among distractors placed at the bodies'
        // own segment lengths from their spheres (so that many points match some edge):
        // up to 64 points the search walks bit sets with the points that fit no labelling
        // blocked; the same points followed by points ≥ 1 m from every other (which fit
        // no edge) take the plain loop over every point. The bodies' states must be the
        // same to the last bit.
        use navtwin_core::seeded::SeededRng;
        use rand::{RngExt, SeedableRng};
        let other: Vec<_> = [
            [0.0, 0.0, 0.0],
            [40.0, 39.0, 27.0],
            [33.0, -55.0, 21.0],
            [-30.0, -12.0, 39.0],
        ]
        .map(Point3::from)
        .to_vec();
        let (a, _) = RigidBodyDef::from_markers(1, "A", &design()).unwrap();
        let (b, _) = RigidBodyDef::from_markers(2, "B", &other).unwrap();
        let mut rng = SeededRng::seed_from_u64(12);
        let mut unit =
            || Vector3::new(rng.random::<f64>(), rng.random(), rng.random()) - Vector3::repeat(0.5);
        let (mut labelled, mut trials) = (0, 0);
        for trial in 0..400 {
            let mut seen = Vec::new();
            for (def, centre) in [
                (&a, Vector3::new(-80.0, 0.0, 0.0)),
                (&b, Vector3::new(80.0, 10.0, 0.0)),
            ] {
                let pose = Isometry3::new(centre + unit() * 40.0, unit() * 6.0);
                for (k, p) in def.markers_b.iter().enumerate() {
                    if (trial + k) % 7 != 0 {
                        seen.push(marker(pose * p + unit() * 0.6));
                    }
                }
            }
            for _ in 0..trial % 25 {
                let from = seen[(trial * 7) % seen.len()].position;
                let length = [51.0, 57.0, 62.0, 67.5, 78.4, 99.5][trial % 6];
                seen.push(marker(from + unit().normalize() * length));
            }
            let run = |seen: &[Marker3]| {
                let mut labeller = Labeller::new(LabelParams::default()).unwrap();
                labeller.add(a.clone()).unwrap();
                labeller.add(b.clone()).unwrap();
                let (mut bodies, mut unlabelled) = (Vec::new(), Vec::new());
                labeller.label(seen, &mut bodies, &mut unlabelled);
                (bodies, unlabelled)
            };
            let (masked, left) = run(&seen);
            let n = seen.len();
            seen.extend((0..65).map(|i| marker(Point3::new(1e4 + 1e3 * i as f64, 0.0, 0.0))));
            let (plain, plain_left) = run(&seen);
            assert_eq!(format!("{masked:?}"), format!("{plain:?}"), "trial {trial}");
            assert_eq!(left[..], plain_left[..left.len()], "trial {trial}");
            assert_eq!(plain_left.len() - left.len(), 65);
            assert!(n <= 64);
            labelled += masked.iter().filter(|s| s.tracking_valid).count();
            trials += 1;
        }
        // Most bodies are found (each has at least three of four spheres in view).
        assert!(labelled > trials, "{labelled} of {}", 2 * trials);
    }

    #[test]
    fn without_bodies_every_marker_is_unlabelled_in_order() {
        // The single-marker measurements define no body: the frame's states are emptied and
        // its markers are passed on, in order, as the search with no bodies left them.
        let mut labeller = Labeller::new(LabelParams::default()).unwrap();
        let seen: Vec<_> = design().into_iter().map(marker).collect();
        let (def, _) = RigidBodyDef::from_markers(1, "x", &design()).unwrap();
        let mut with_def = labeller.clone();
        with_def.add(def).unwrap();
        let (mut bodies, mut unlabelled) = (Vec::new(), vec![Point3::origin()]);
        with_def.label(&seen[..2], &mut bodies, &mut unlabelled);
        assert_eq!(bodies.len(), 1);
        labeller.label(&seen, &mut bodies, &mut unlabelled);
        assert!(bodies.is_empty());
        assert_eq!(unlabelled, design());
    }

    #[test]
    fn reused_states_take_the_bodies_names() {
        // A frame's states are reused (frame_into): a name is copied only when it differs,
        // so a state left by another labeller is renamed and a kept one stays as it is.
        let seen: Vec<_> = design().into_iter().map(marker).collect();
        let labelled_as = |name: &str, bodies: &mut Vec<RigidBodyState>| {
            let mut labeller = Labeller::new(LabelParams::default()).unwrap();
            labeller
                .add(RigidBodyDef::from_markers(1, name, &design()).unwrap().0)
                .unwrap();
            labeller.label(&seen, bodies, &mut Vec::new());
            bodies[0].name.clone()
        };
        let mut bodies = Vec::new();
        assert_eq!(labelled_as("tool", &mut bodies), "tool");
        assert_eq!(labelled_as("tool", &mut bodies), "tool");
        assert_eq!(labelled_as("mock-up", &mut bodies), "mock-up");
    }

    /// [`fill_fits`] as it was, testing every edge (in any order): its oracle.
    fn fill_fits_every_edge(
        edges: &[(usize, f64)],
        dist: &[f64],
        n: usize,
        params: &LabelParams,
        blocked: u64,
        fits: &mut [u64],
    ) -> u64 {
        let (tol, partners) = (params.distance_tolerance_mm, params.min_markers - 1);
        let (mut shortest, mut longest) = (f64::INFINITY, f64::NEG_INFINITY);
        for &(_, body_kl) in edges {
            shortest = shortest.min(body_kl);
            longest = longest.max(body_kl);
        }
        let below = (shortest - tol) * (1.0 - 1e-9) - 1e-9;
        let above = (longest + tol) * (1.0 + 1e-9) + 1e-9;
        let mut count = [0u8; 64];
        let mut rest = !blocked & low_bits(n);
        while rest != 0 {
            let j = rest.trailing_zeros() as usize;
            rest &= rest - 1;
            let mut others = rest;
            while others != 0 {
                let i = others.trailing_zeros() as usize;
                others &= others - 1;
                let d_ij = dist[j * n + i];
                if d_ij < below || d_ij > above {
                    continue;
                }
                let mut any = false;
                for &(edge, body_kl) in edges {
                    if (body_kl - d_ij).abs() <= tol {
                        fits[edge * n + j] |= 1u64 << i;
                        fits[edge * n + i] |= 1u64 << j;
                        any = true;
                    }
                }
                if any {
                    count[i] += 1;
                    count[j] += 1;
                }
            }
        }
        (0..n)
            .filter(|&i| usize::from(count[i]) >= partners)
            .fold(0u64, |bits, i| bits | (1u64 << i))
    }

    #[test]
    fn bit_sets_from_sorted_edges_are_those_of_every_edge() {
        // Random bodies (some edges of equal length, some within the tolerance of another)
        // and distance matrices whose entries sit at an edge's length ± the tolerance, one
        // rounding either side of it, or anywhere near: the same bit sets, the same points.
        use navtwin_core::seeded::SeededRng;
        use rand::{RngExt, SeedableRng};
        let mut rng = SeededRng::seed_from_u64(31);
        for trial in 0..3000 {
            let params = LabelParams {
                distance_tolerance_mm: [2.0, 0.5, 3.3][trial % 3],
                min_markers: 3 + trial % 2,
                ..LabelParams::default()
            };
            let tol = params.distance_tolerance_mm;
            let m = 3 + trial % 4;
            let mut body_dist = vec![0.0; m * m];
            for k in 1..m {
                for l in 0..k {
                    let d = match rng.random_range(0..4) {
                        0 if k * m + l > m => body_dist[m],
                        1 => 50.0 + tol * rng.random::<f64>(),
                        _ => 30.0 + 90.0 * rng.random::<f64>(),
                    };
                    body_dist[k * m + l] = d;
                    body_dist[l * m + k] = d;
                }
            }
            let mut labeller = Labeller::new(params).unwrap();
            let markers_b = (0..m).map(|_| Point3::origin()).collect();
            let def = RigidBodyDef {
                id: 1,
                name: "x".into(),
                markers_b,
            };
            labeller.add(def).unwrap();
            // Replaces the definition's (all zero) lengths by the random ones, sorted as add
            // sorts them, and keeps them unsorted for the oracle.
            let unsorted: Vec<(usize, f64)> = (1..m)
                .flat_map(|k| (0..k).map(move |l| k * m + l))
                .map(|edge| (edge, body_dist[edge]))
                .collect();
            let mut sorted = unsorted.clone();
            sorted.sort_by(|a, b| a.1.total_cmp(&b.1));
            labeller.body_edges[0] = sorted;
            let n = 2 + trial % 63;
            let mut dist = vec![0.0; n * n];
            for j in 1..n {
                for i in 0..j {
                    let edge = unsorted[rng.random_range(0..unsorted.len())].1;
                    let d = match rng.random_range(0..5) {
                        0 => edge + tol,
                        1 => edge - tol,
                        2 => (edge + tol) * (1.0 + f64::EPSILON),
                        3 => (edge - tol) * (1.0 - f64::EPSILON),
                        _ => edge + 3.0 * tol * (2.0 * rng.random::<f64>() - 1.0),
                    };
                    dist[j * n + i] = d;
                    dist[i * n + j] = d;
                }
            }
            let blocked = rng.random::<u64>() & rng.random::<u64>();
            let (mut fits, mut want) = (vec![0; m * m * n], vec![0; m * m * n]);
            let got = fill_fits(
                &labeller.body_edges[0],
                &dist,
                n,
                &params,
                blocked,
                &mut fits,
            );
            let oracle = fill_fits_every_edge(&unsorted, &dist, n, &params, blocked, &mut want);
            assert_eq!((got, &fits), (oracle, &want), "trial {trial}");
        }
    }

    #[test]
    fn refuses_bodies_of_fewer_than_three_spheres() {
        assert!(RigidBodyDef::from_markers(1, "x", &design()[..2]).is_err());
        let mut l = Labeller::new(LabelParams::default()).unwrap();
        let def = RigidBodyDef {
            id: 1,
            name: "x".into(),
            markers_b: design()[..2].to_vec(),
        };
        assert!(l.add(def).is_err());
        assert!(
            Labeller::new(LabelParams {
                min_markers: 2,
                ..LabelParams::default()
            })
            .is_err()
        );
    }
}
