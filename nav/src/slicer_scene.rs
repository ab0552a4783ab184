//! The Slicer side of navigation, ready to open (thesis §8): STL models of the mock-up and
//! of the end-effector, and a Slicer scene (`.mrml`) wiring them to the transforms the
//! service streams and receives.
//!
//! In the thesis the operator planned in 3D Slicer with the mock-up model, an opaque
//! end-effector on the robot's current pose and a half-transparent one on the target, which
//! the operator moved with respect to the mock-up. [`write_scene`] writes that scene for a
//! live configuration:
//!
//! - `mockup.stl`: the CNC mock-up as designed (Table 6.1) in its model frame M — the
//!   40 mm block below the groove floor, the 36 towers and, on each tower top, the
//!   centre-drill mark of the fiducial (a cone [`MARK_DEPTH_MM`] deep whose apex lies below
//!   the fiducial). One closed, consistently oriented triangle mesh (every edge shared by
//!   exactly two triangles, in opposite directions; normals outwards);
//! - `end_effector.stl`: the navigation end-effector in its tip frame (the frame of
//!   `Current` and of `Target`): the point at the origin, the rod along +z back to the
//!   flange face at z = −`tool_length_mm` (the service's `F_T_tool` is a translation of
//!   `tool_length_mm` along flange z), and a disc standing for the robot's flange behind it.
//!   One closed solid of revolution;
//! - `navtwin.mrml`: the scene. Slicer's world is the robot base R, as the service streams
//!   it. `Reference` (R_T_M, streamed) carries the mock-up model; `Target` is a child of
//!   `Reference`, so its matrix to parent is the pose in M the service expects, and carries
//!   the half-transparent end-effector and the interaction handles; `Current`
//!   (R_T_F·F_T_tool, streamed) carries the opaque end-effector; an `IGTLStatus` node named
//!   after `navigation.status_name` receives the service's STATUS messages and a text node
//!   (`NavigationStatus`) the same as STRING, which Slicer shows; an OpenIGTLinkIF
//!   connector (client of the `[slicer]` server) lists `Reference`, `Current`, the status
//!   and its text as incoming and `Target` as outgoing.
//!
//! With `[calibration] phantom` the model is that phantom instead
//! ([`navtwin_model::phantom::NavigationModel`], as the service navigates on it):
//! `phantom.stl`, its solid as the service keeps the tool out of it (the fiducials'
//! bounding box grown by `phantom_margin_mm`, half-transparent), and `fiducials.mrk.json`,
//! its fiducials as a Slicer point list, both under `Reference`; the initial target is above
//! its first fiducial. A phantom without a stated margin has no solid: no scene is written
//! (the service would refuse every target on it).
//!
//! The names are the configuration's device names
//! ([`NavigationConfig::device_names`]: the thesis' `Reference`, `Current`, `Target` or
//! SlicerIGT's `MockupToRas`, `ToolTipToRas`, `TargetToMockup`) that the service uses. Coordinates are millimetres and are Slicer's RAS as they are: the STL
//! headers say `SPACE=RAS` and the storage nodes `coordinateSystem="RAS"`, so Slicer does
//! not flip them to LPS. See `docs/slicer.md`.

use crate::config::{LiveConfig, NavigationConfig};
use crate::service::PhantomSource;
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use navtwin_core::Pose;
use navtwin_devices::device_set::SlicerConfig;
use navtwin_devices::markups::Markups;
use navtwin_model::mockup::{Block, MARK_DEPTH_MM, NominalMockup, TriMesh};
use navtwin_model::phantom::NavigationModel;
use navtwin_model::tools::NavigationTip;
use quick_xml::Writer;
use quick_xml::events::{BytesDecl, BytesStart, BytesText, Event};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// File name of the mock-up model.
pub const MOCKUP_STL: &str = "mockup.stl";
/// File name of the end-effector model.
pub const END_EFFECTOR_STL: &str = "end_effector.stl";
/// File name of the scene.
pub const SCENE_MRML: &str = "navtwin.mrml";
/// File name of a phantom's solid (its fiducials' grown bounding box).
pub const PHANTOM_STL: &str = "phantom.stl";
/// File name of a phantom's fiducials (a Slicer point list, LPS as Slicer writes).
pub const FIDUCIALS_MRK_JSON: &str = "fiducials.mrk.json";

/// Radius of a fiducial's centre-drill mark on the tower top (mm): the cone a 118° drill
/// point (the M1.6×4 centre drill of thesis §6.1) leaves at [`MARK_DEPTH_MM`].
pub const MARK_RADIUS_MM: f64 = 0.041_607;
/// Vertices of the mark's rim (a multiple of 4: a quarter per side of the tower top).
const MARK_RIM_VERTICES: usize = 8;

/// Height of the initial target above the first fiducial (mm), tool z pointing into the
/// model: the scene opens with the target clear of the mock-up.
pub const INITIAL_TARGET_STANDOFF_MM: f64 = 20.0;

/// Slicer's default OpenIGTLink port, used when the `[slicer]` port is 0 (picked at start).
pub const DEFAULT_IGTL_PORT: u16 = 18944;

/// Why the scene could not be generated or written.
#[derive(Debug, Error)]
pub enum SlicerSceneError {
    /// A file or the output directory could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The geometry cannot be modelled (e.g. a tool length not above the point's length).
    #[error("{0}")]
    Invalid(String),
    /// The configuration's phantom cannot be read.
    #[error(transparent)]
    Phantom(Box<crate::error::LiveError>),
    /// The phantom's fiducials could not be written as markups.
    #[error(transparent)]
    Markups(#[from] navtwin_devices::markups::MarkupsError),
}

/// Result of the scene generator.
pub type Result<T> = std::result::Result<T, SlicerSceneError>;

/// The device names the scene wires (OpenIGTLink device names of the service).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneNames {
    /// `R_T_M`, streamed by the service: parent of the mock-up and of the target.
    pub reference: String,
    /// `R_T_F·F_T_tool`, streamed by the service: the robot's end-effector now.
    pub current: String,
    /// The target pose in M, sent by Slicer.
    pub target: String,
    /// Device name of the service's STATUS messages.
    pub status: String,
    /// Device name of the same as STRING (`NavigationStatus`).
    pub status_text: String,
}

impl SceneNames {
    /// The service's names: the configuration's device names.
    pub fn of(navigation: &NavigationConfig) -> Self {
        let n = navigation.device_names();
        Self {
            status_text: n.status_text(),
            reference: n.reference,
            current: n.current,
            target: n.target,
            status: n.status,
        }
    }
}

/// Where Slicer's OpenIGTLinkIF connector connects (the service is the server).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConnectorSpec {
    /// Host name or address of the service.
    pub host: String,
    /// Its port.
    pub port: u16,
}

impl ConnectorSpec {
    /// The connector for a `[slicer]` section: the bind address (loopback for an unspecified
    /// one) and port ([`DEFAULT_IGTL_PORT`] for 0); none without a Slicer link.
    pub fn of(slicer: &SlicerConfig) -> Option<Self> {
        match slicer {
            SlicerConfig::None => None,
            SlicerConfig::Openigtlink { bind, port } => Some(Self {
                host: if bind.is_unspecified() {
                    "127.0.0.1".to_owned()
                } else {
                    bind.to_string()
                },
                port: if *port == 0 { DEFAULT_IGTL_PORT } else { *port },
            }),
        }
    }
}

/// The end-effector model's dimensions (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndEffectorModel {
    /// Flange face to the point, along flange z (`navigation.tool_length_mm`).
    pub tool_length_mm: f64,
    /// Rod radius (the sim's navigation tip).
    pub rod_radius_mm: f64,
    /// Length of the conical point at the rod's end.
    pub point_length_mm: f64,
    /// Radius of the disc standing for the robot's flange.
    pub flange_radius_mm: f64,
    /// Thickness of that disc, behind the flange face.
    pub flange_thickness_mm: f64,
    /// Facets around the axis.
    pub segments: usize,
}

impl EndEffectorModel {
    /// The navigation end-effector of a configuration: its tool length, the rod radius of
    /// navtwin-sim's [`NavigationTip`], a point two rod radii long, and a Ø 40 × 6 mm disc
    /// for the flange (for the eye; the KR6's flange is ISO 9409-1-31.5).
    pub fn of(navigation: &NavigationConfig) -> Self {
        let tip = NavigationTip::default();
        Self {
            tool_length_mm: navigation.tool_length_mm,
            rod_radius_mm: tip.rod_radius_mm,
            point_length_mm: 2.0 * tip.rod_radius_mm,
            flange_radius_mm: 20.0,
            flange_thickness_mm: 6.0,
            segments: 32,
        }
    }
}

/// What [`write_scene`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneFiles {
    /// The scene file.
    pub scene: PathBuf,
    /// The model's solid: the mock-up, or the phantom's grown box.
    pub mockup: PathBuf,
    /// A phantom's fiducials (none for the thesis mock-up).
    pub fiducials: Option<PathBuf>,
    /// The end-effector model.
    pub end_effector: PathBuf,
    /// Triangles of the mock-up model.
    pub mockup_triangles: usize,
    /// Triangles of the end-effector model.
    pub end_effector_triangles: usize,
    /// The names wired.
    pub names: SceneNames,
    /// The connector written, if the configuration has a Slicer link.
    pub connector: Option<ConnectorSpec>,
}

/// The initial target: [`INITIAL_TARGET_STANDOFF_MM`] above the first fiducial, tool z
/// along −z of M (into the model), tool x along x of M.
pub fn initial_target(fiducials: &[Point3<f64>]) -> Pose {
    let above = fiducials.first().map_or(Vector3::zeros(), |p| p.coords)
        + Vector3::new(0.0, 0.0, INITIAL_TARGET_STANDOFF_MM);
    // Half a turn about x, written exactly (no 1e-16 residue in the scene file).
    let flip = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
    Pose::from_parts(Rotation3::from_matrix_unchecked(flip), above)
}

/// Writes the mock-up and end-effector models and the scene into `dir` (created if
/// needed), each file atomically (a temporary file renamed over it).
pub fn write_scene(dir: &Path, config: &LiveConfig) -> Result<SceneFiles> {
    let names = SceneNames::of(&config.navigation);
    let connector = ConnectorSpec::of(config.slicer());
    let source = PhantomSource::of(&config.calibration);
    let model = PhantomSource::model(source.as_ref())
        .map_err(|e| SlicerSceneError::Phantom(Box::new(e)))?;
    let (model_mesh, model_nodes, title) = match &model {
        NavigationModel::Mockup(mockup) => (
            mockup_mesh(mockup)?,
            SceneModel::mockup(),
            "navtwin mock-up (Table 6.1) in M, mm".to_owned(),
        ),
        NavigationModel::Phantom { .. } if !model.solid_known() => {
            return Err(SlicerSceneError::Invalid(format!(
                "{model}: no scene without its solid (set [calibration] phantom_margin_mm; the service refuses every target on it)"
            )));
        }
        NavigationModel::Phantom { .. } => (
            TriMesh::of_blocks(&model.blocks()),
            SceneModel {
                key: "Phantom",
                file: PHANTOM_STL.to_owned(),
                opacity: 0.5,
                description: format!("{model} in M (mm), as navtwin keeps the tool out of it"),
                fiducials_file: Some(FIDUCIALS_MRK_JSON.to_owned()),
            },
            format!("navtwin phantom solid in M, mm: {model}"),
        ),
    };
    let tool = EndEffectorModel::of(&config.navigation);
    let tool_mesh = end_effector_mesh(&tool)?;
    std::fs::create_dir_all(dir).map_err(|source| SlicerSceneError::Write {
        path: dir.to_owned(),
        source,
    })?;
    let files = SceneFiles {
        scene: dir.join(SCENE_MRML),
        mockup: dir.join(&model_nodes.file),
        fiducials: model_nodes.fiducials_file.as_ref().map(|f| dir.join(f)),
        end_effector: dir.join(END_EFFECTOR_STL),
        mockup_triangles: model_mesh.triangles.len(),
        end_effector_triangles: tool_mesh.triangles.len(),
        names: names.clone(),
        connector: connector.clone(),
    };
    write_file(&files.mockup, stl_bytes(&model_mesh, &title))?;
    if let Some(path) = &files.fiducials {
        Markups::from_positions("Fiducials", model.fiducials()).write_mrk_json(path)?;
    }
    write_file(
        &files.end_effector,
        stl_bytes(&tool_mesh, "navtwin end-effector in its tip frame, mm"),
    )?;
    let spec = SceneSpec {
        names,
        connector,
        m_t_target: initial_target(model.fiducials()),
        model: model_nodes,
        end_effector_file: END_EFFECTOR_STL.to_owned(),
    };
    write_file(&files.scene, scene_xml(&spec))?;
    Ok(files)
}

/// Replaces `path` with the `bytes` made for it, atomically
/// ([`navtwin_devices::atomic_file::write`]: a temporary file in the directory, synced,
/// renamed over `path`, the directory synced): a reader sees the old file or the whole new
/// one.
fn write_file(path: &Path, bytes: std::io::Result<Vec<u8>>) -> Result<()> {
    bytes
        .and_then(|b| navtwin_devices::atomic_file::write(path, &b))
        .map_err(|source| SlicerSceneError::Write {
            path: path.to_owned(),
            source,
        })
}

// ---------------------------------------------------------------------------------------
// Meshes

/// Vertices of a mesh, shared by key.
struct VertexPool<K> {
    mesh: TriMesh,
    index: HashMap<K, u32>,
}

impl<K: std::hash::Hash + Eq> VertexPool<K> {
    fn new() -> Self {
        Self {
            mesh: TriMesh::default(),
            index: HashMap::new(),
        }
    }

    fn get(&mut self, key: K, p: Point3<f64>) -> u32 {
        let mesh = &mut self.mesh;
        *self.index.entry(key).or_insert_with(|| {
            mesh.vertices.push(p);
            (mesh.vertices.len() - 1) as u32
        })
    }

    fn add(&mut self, p: Point3<f64>) -> u32 {
        self.mesh.vertices.push(p);
        (self.mesh.vertices.len() - 1) as u32
    }

    fn tri(&mut self, a: u32, b: u32, c: u32) {
        self.mesh.triangles.push([a, b, c]);
    }
}

/// A vertex key of the mock-up's grid: column (x, y index) and height (its bits).
type GridKey = (usize, usize, u64);

/// Sorted distinct values (within 1 µm).
fn breaks(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() < 1e-3);
    v
}

fn block_min(b: &Block) -> Point3<f64> {
    b.center - b.half_extents
}

fn block_max(b: &Block) -> Point3<f64> {
    b.center + b.half_extents
}

/// The mock-up as one closed triangle mesh in M (mm): a height field over the base's
/// footprint — the base block, the towers standing on its top face (the groove floor), and
/// on each fiducial's tower top the centre-drill mark, a cone [`MARK_RADIUS_MM`] wide whose
/// apex is [`MARK_DEPTH_MM`] below the fiducial. Walls are split wherever a neighbouring
/// face ends, so no vertex lies inside another triangle's edge.
///
/// Refuses a mock-up without a base, with a tower not standing on the base inside its
/// footprint, or with a fiducial not at the centre of a tower top (the two-plane prototype).
pub fn mockup_mesh(mockup: &NominalMockup) -> Result<TriMesh> {
    let invalid = |m: String| SlicerSceneError::Invalid(format!("mock-up model: {m}"));
    let base = mockup
        .blocks
        .iter()
        .find(|b| b.tower.is_none())
        .ok_or_else(|| invalid("no base block".into()))?;
    let (lo, hi) = (block_min(base), block_max(base));
    let towers: Vec<&Block> = mockup.blocks.iter().filter(|b| b.tower.is_some()).collect();
    for t in &towers {
        let (tl, th) = (block_min(t), block_max(t));
        if (tl.z - hi.z).abs() > 1e-9
            || tl.x < lo.x - 1e-9
            || tl.y < lo.y - 1e-9
            || th.x > hi.x + 1e-9
            || th.y > hi.y + 1e-9
        {
            return Err(invalid(format!(
                "tower {:?} does not stand on the base inside its footprint",
                t.tower
            )));
        }
    }
    let xs = breaks(
        [lo.x, hi.x]
            .into_iter()
            .chain(towers.iter().flat_map(|t| [block_min(t).x, block_max(t).x])),
    );
    let ys = breaks(
        [lo.y, hi.y]
            .into_iter()
            .chain(towers.iter().flat_map(|t| [block_min(t).y, block_max(t).y])),
    );
    let (nx, ny) = (xs.len() - 1, ys.len() - 1);
    let bottom = lo.z;
    // Top height of each cell, and the fiducial marked on it.
    let mut height = vec![vec![hi.z; ny]; nx];
    for (i, row) in height.iter_mut().enumerate() {
        for (j, h) in row.iter_mut().enumerate() {
            let c = Point3::new((xs[i] + xs[i + 1]) / 2.0, (ys[j] + ys[j + 1]) / 2.0, 0.0);
            for t in &towers {
                let (tl, th) = (block_min(t), block_max(t));
                if (tl.x..=th.x).contains(&c.x) && (tl.y..=th.y).contains(&c.y) {
                    *h = h.max(th.z);
                }
            }
        }
    }
    let mut mark: HashMap<(usize, usize), Point3<f64>> = HashMap::new();
    for f in &mockup.fiducials {
        let cell = (0..nx)
            .flat_map(|i| (0..ny).map(move |j| (i, j)))
            .find(|&(i, j)| {
                ((xs[i] + xs[i + 1]) / 2.0 - f.x).abs() < 1e-6
                    && ((ys[j] + ys[j + 1]) / 2.0 - f.y).abs() < 1e-6
                    && (height[i][j] - f.z).abs() < 1e-6
            })
            .ok_or_else(|| invalid(format!("fiducial {f} is not at a tower-top centre")))?;
        if mark.insert(cell, *f).is_some() {
            return Err(invalid(format!("two fiducials on one tower top at {f}")));
        }
    }
    // Heights present at each vertex column: the bottom and the tops of the cells around.
    let cell_height = |i: isize, j: isize| -> Option<f64> {
        (i >= 0 && j >= 0 && (i as usize) < nx && (j as usize) < ny)
            .then(|| height[i as usize][j as usize])
    };
    let column = |i: usize, j: usize| -> Vec<f64> {
        let (i, j) = (i as isize, j as isize);
        let mut hs = vec![bottom];
        for (di, dj) in [(-1, -1), (0, -1), (-1, 0), (0, 0)] {
            if let Some(h) = cell_height(i + di, j + dj) {
                hs.push(h);
            }
        }
        breaks(hs.into_iter())
    };
    let mut pool: VertexPool<GridKey> = VertexPool::new();
    let v = |pool: &mut VertexPool<GridKey>, i: usize, j: usize, z: f64| {
        pool.get((i, j, z.to_bits()), Point3::new(xs[i], ys[j], z))
    };
    // Tops (normals up) and bottoms (normals down).
    for (i, row) in height.iter().enumerate() {
        for (j, &h) in row.iter().enumerate() {
            let c = [
                v(&mut pool, i, j, h),
                v(&mut pool, i + 1, j, h),
                v(&mut pool, i + 1, j + 1, h),
                v(&mut pool, i, j + 1, h),
            ];
            match mark.get(&(i, j)) {
                None => {
                    pool.tri(c[0], c[1], c[2]);
                    pool.tri(c[0], c[2], c[3]);
                }
                Some(f) => push_mark(&mut pool, c, f),
            }
            let b = [
                v(&mut pool, i, j, bottom),
                v(&mut pool, i + 1, j, bottom),
                v(&mut pool, i + 1, j + 1, bottom),
                v(&mut pool, i, j + 1, bottom),
            ];
            pool.tri(b[0], b[2], b[1]);
            pool.tri(b[0], b[3], b[2]);
        }
    }
    // Walls between cells of different heights and around the outside: each from the
    // lower side's top (the bottom outside) to the higher side's, facing the lower side.
    // `left` and `right` are the wall's vertical edges as seen from the side it faces.
    for j in 0..=ny {
        for i in 0..nx {
            let below = cell_height(i as isize, j as isize - 1).unwrap_or(bottom);
            let above = cell_height(i as isize, j as isize).unwrap_or(bottom);
            if below == above {
                continue;
            }
            let (left, right) = if above > below {
                ((i, j), (i + 1, j))
            } else {
                ((i + 1, j), (i, j))
            };
            push_wall(
                &mut pool,
                &v,
                &column,
                left,
                right,
                below.min(above),
                below.max(above),
            );
        }
    }
    for i in 0..=nx {
        for j in 0..ny {
            let west = cell_height(i as isize - 1, j as isize).unwrap_or(bottom);
            let east = cell_height(i as isize, j as isize).unwrap_or(bottom);
            if west == east {
                continue;
            }
            let (left, right) = if east > west {
                ((i, j + 1), (i, j))
            } else {
                ((i, j), (i, j + 1))
            };
            push_wall(
                &mut pool,
                &v,
                &column,
                left,
                right,
                west.min(east),
                west.max(east),
            );
        }
    }
    Ok(pool.mesh)
}

/// A tower top with its centre-drill mark: the four corners `c` (counter-clockwise from
/// above) around a rim of [`MARK_RIM_VERTICES`] at the top's height, and the rim around the
/// cone's apex below the fiducial `f`.
fn push_mark(pool: &mut VertexPool<GridKey>, c: [u32; 4], f: &Point3<f64>) {
    let n = MARK_RIM_VERTICES;
    // Rim vertex 0 towards corner 0 (−x, −y), counter-clockwise: corner k is towards rim
    // vertex k·n/4.
    let rim: Vec<u32> = (0..n)
        .map(|k| {
            let a = 1.25 * std::f64::consts::PI + 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            pool.add(Point3::new(
                f.x + MARK_RADIUS_MM * a.cos(),
                f.y + MARK_RADIUS_MM * a.sin(),
                f.z,
            ))
        })
        .collect();
    let q = n / 4;
    for side in 0..4 {
        let (a, b) = (c[side], c[(side + 1) % 4]);
        let first = side * q;
        let mid = first + q / 2;
        for k in first..mid {
            pool.tri(a, rim[(k + 1) % n], rim[k]);
        }
        pool.tri(a, b, rim[mid % n]);
        for k in mid..first + q {
            pool.tri(b, rim[(k + 1) % n], rim[k]);
        }
    }
    let apex = pool.add(Point3::new(f.x, f.y, f.z - MARK_DEPTH_MM));
    for k in 0..n {
        pool.tri(rim[k], rim[(k + 1) % n], apex);
    }
}

/// A vertical wall between the columns `left` and `right` (grid vertices) from `lo` to
/// `hi`, its vertical edges split at every height of their columns in between: a strip of
/// triangles zipped up the two edges, counter-clockwise seen from the side it faces.
fn push_wall(
    pool: &mut VertexPool<GridKey>,
    v: &impl Fn(&mut VertexPool<GridKey>, usize, usize, f64) -> u32,
    column: &impl Fn(usize, usize) -> Vec<f64>,
    left: (usize, usize),
    right: (usize, usize),
    lo: f64,
    hi: f64,
) {
    let span = |(i, j): (usize, usize)| -> Vec<f64> {
        column(i, j)
            .into_iter()
            .filter(|&z| z >= lo && z <= hi)
            .collect()
    };
    let (l, r) = (span(left), span(right));
    let (mut il, mut ir) = (0, 0);
    while il + 1 < l.len() || ir + 1 < r.len() {
        let a = v(pool, left.0, left.1, l[il]);
        let b = v(pool, right.0, right.1, r[ir]);
        if ir + 1 < r.len() && (il + 1 == l.len() || r[ir + 1] <= l[il + 1]) {
            let c = v(pool, right.0, right.1, r[ir + 1]);
            pool.tri(a, b, c);
            ir += 1;
        } else {
            let c = v(pool, left.0, left.1, l[il + 1]);
            pool.tri(a, b, c);
            il += 1;
        }
    }
}

/// The end-effector in its tip frame (mm): a solid of revolution about z — the disc for the
/// flange from z = −(tool length + thickness) to the flange face at z = −tool length, the
/// rod from there towards the tip, and the conical point ending at the origin. Closed,
/// normals outwards.
pub fn end_effector_mesh(e: &EndEffectorModel) -> Result<TriMesh> {
    let positive = [
        ("tool length", e.tool_length_mm),
        ("rod radius", e.rod_radius_mm),
        ("point length", e.point_length_mm),
        ("flange radius", e.flange_radius_mm),
        ("flange thickness", e.flange_thickness_mm),
    ];
    if let Some((what, x)) = positive
        .iter()
        .find(|(_, x)| !navtwin_core::finite::is_positive(*x))
    {
        return Err(SlicerSceneError::Invalid(format!(
            "end-effector model: {what} {x} mm must be > 0"
        )));
    }
    if e.tool_length_mm <= e.point_length_mm {
        return Err(SlicerSceneError::Invalid(format!(
            "end-effector model: tool length {} mm must exceed the point's {} mm",
            e.tool_length_mm, e.point_length_mm
        )));
    }
    if e.segments < 3 {
        return Err(SlicerSceneError::Invalid(
            "end-effector model: at least 3 segments".into(),
        ));
    }
    let face = -e.tool_length_mm;
    let back = face - e.flange_thickness_mm;
    // Profile (radius, z) from the back pole to the tip pole.
    let profile = [
        (0.0, back),
        (e.flange_radius_mm, back),
        (e.flange_radius_mm, face),
        (e.rod_radius_mm, face),
        (e.rod_radius_mm, -e.point_length_mm),
        (0.0, 0.0),
    ];
    Ok(lathe(&profile, e.segments))
}

/// Revolves a profile of (radius, z) about z in `n` segments; the first and last points are
/// on the axis (poles). With the profile going from the bottom pole outwards and up to the
/// top pole, the normals point outwards.
fn lathe(profile: &[(f64, f64)], n: usize) -> TriMesh {
    let mut pool: VertexPool<()> = VertexPool::new();
    let last = profile.len() - 1;
    let ring = |pool: &mut VertexPool<()>, (r, z): (f64, f64)| -> Vec<u32> {
        (0..n)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                pool.add(Point3::new(r * a.cos(), r * a.sin(), z))
            })
            .collect()
    };
    let bottom = pool.add(Point3::new(0.0, 0.0, profile[0].1));
    let rings: Vec<Vec<u32>> = profile[1..last]
        .iter()
        .map(|&p| ring(&mut pool, p))
        .collect();
    let top = pool.add(Point3::new(0.0, 0.0, profile[last].1));
    for k in 0..n {
        let k1 = (k + 1) % n;
        pool.tri(bottom, rings[0][k1], rings[0][k]);
        for w in rings.windows(2) {
            let (a, b, c, d) = (w[0][k], w[0][k1], w[1][k1], w[1][k]);
            pool.tri(a, b, c);
            pool.tri(a, c, d);
        }
        let end = &rings[rings.len() - 1];
        pool.tri(end[k], end[k1], top);
    }
    pool.mesh
}

/// A binary STL of `mesh` (f32, normals from the winding), written by stl_io; the 80-byte
/// header (stl_io leaves it zero) carries `title` and `SPACE=RAS` (Slicer then takes the
/// coordinates as they are). An in-memory write: the `io::Result` is stl_io's.
pub fn stl_bytes(mesh: &TriMesh, title: &str) -> std::io::Result<Vec<u8>> {
    let mut header = format!("{title}; SPACE=RAS").into_bytes();
    // A binary STL must not start like an ASCII one.
    if header.starts_with(b"solid") {
        header.insert(0, b' ');
    }
    header.resize(STL_HEADER_BYTES, b' ');
    let f32s = |v: &Vector3<f64>| stl_io::Vector::new([v.x as f32, v.y as f32, v.z as f32]);
    let triangles = mesh.triangles.iter().map(|t| {
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
        let normal = (b - a)
            .cross(&(c - a))
            .try_normalize(0.0)
            .unwrap_or_default();
        stl_io::Triangle {
            normal: f32s(&normal),
            vertices: [a, b, c].map(|p| f32s(&p.coords)),
        }
    });
    let mut out = Vec::with_capacity(STL_HEADER_BYTES + 4 + 50 * mesh.triangles.len());
    stl_io::write_stl(&mut out, triangles)?;
    out[..STL_HEADER_BYTES].copy_from_slice(&header);
    Ok(out)
}

/// Bytes of a binary STL's header.
const STL_HEADER_BYTES: usize = 80;

// ---------------------------------------------------------------------------------------
// The scene

/// What the scene file says.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSpec {
    /// The device names.
    pub names: SceneNames,
    /// The connector, if any.
    pub connector: Option<ConnectorSpec>,
    /// The target's initial pose in M.
    pub m_t_target: Pose,
    /// The model the targets are in, under the `Reference` transform.
    pub model: SceneModel,
    /// The end-effector model's file, relative to the scene.
    pub end_effector_file: String,
}

/// The model of a scene: the thesis mock-up, or a phantom with its fiducials.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneModel {
    /// The model node's name (and its nodes' ID suffix).
    pub key: &'static str,
    /// Its STL file, relative to the scene.
    pub file: String,
    /// Its opacity.
    pub opacity: f64,
    /// Its description in the scene.
    pub description: String,
    /// Its fiducials' `.mrk.json`, relative to the scene (none: the mock-up, whose
    /// fiducials are its tower tops).
    pub fiducials_file: Option<String>,
}

impl SceneModel {
    /// The CNC mock-up of Table 6.1 ([`MOCKUP_STL`]).
    pub fn mockup() -> Self {
        Self {
            key: "MockUp",
            file: MOCKUP_STL.to_owned(),
            opacity: 1.0,
            description: "the CNC mock-up of thesis Table 6.1 in M (mm)".to_owned(),
            fiducials_file: None,
        }
    }
}

/// Node IDs of the scene.
mod id {
    pub const REFERENCE: &str = "vtkMRMLLinearTransformNodeReference";
    pub const CURRENT: &str = "vtkMRMLLinearTransformNodeCurrent";
    pub const TARGET: &str = "vtkMRMLLinearTransformNodeTarget";
    pub const TARGET_DISPLAY: &str = "vtkMRMLTransformDisplayNodeTarget";
    pub const STATUS: &str = "vtkMRMLIGTLStatusNodeNavigation";
    pub const STATUS_TEXT: &str = "vtkMRMLTextNodeNavigationStatus";
    pub const CONNECTOR: &str = "vtkMRMLIGTLConnectorNodeNavtwin";
}

/// quick-xml's writer of the scene, one space of indent a level.
type Mrml = Writer<Vec<u8>>;

/// One element without content, `<tag` and each attribute on a line of its own, then
/// `></tag>` (quick-xml escapes the values).
fn element(out: &mut Mrml, tag: &str, attributes: &[(&str, String)]) -> std::io::Result<()> {
    attributes
        .iter()
        .fold(out.create_element(tag), |e, (k, v)| {
            e.new_line().with_attribute((*k, v.as_str()))
        })
        .write_text_content(BytesText::new(""))
        .map(|_| ())
}

/// A 4×4 matrix as MRML writes it: 16 numbers, row by row.
fn matrix_text(p: &Pose) -> String {
    let m = p.to_matrix4();
    let mut s = Vec::with_capacity(16);
    for r in 0..4 {
        for c in 0..4 {
            s.push(format!("{}", m[(r, c)]));
        }
    }
    s.join(" ")
}

fn colour(rgb: [f64; 3]) -> String {
    format!("{} {} {}", rgb[0], rgb[1], rgb[2])
}

/// A model node with its display and storage nodes, under a transform.
struct ModelNodes<'a> {
    key: &'a str,
    name: &'a str,
    file: &'a str,
    transform: &'a str,
    rgb: [f64; 3],
    opacity: f64,
    description: &'a str,
}

fn model(out: &mut Mrml, m: &ModelNodes) -> std::io::Result<()> {
    let display = format!("vtkMRMLModelDisplayNode{}", m.key);
    let storage = format!("vtkMRMLModelStorageNode{}", m.key);
    element(
        out,
        "ModelStorage",
        &[
            ("id", storage.clone()),
            ("name", format!("{}Storage", m.name)),
            ("hideFromEditors", "true".into()),
            ("fileName", m.file.to_owned()),
            ("coordinateSystem", "RAS".into()),
        ],
    )?;
    element(
        out,
        "ModelDisplay",
        &[
            ("id", display.clone()),
            ("name", format!("{}Display", m.name)),
            ("hideFromEditors", "true".into()),
            ("color", colour(m.rgb)),
            ("opacity", format!("{}", m.opacity)),
            ("visibility", "true".into()),
            ("visibility2D", "true".into()),
            ("visibility3D", "true".into()),
            ("backfaceCulling", "false".into()),
        ],
    )?;
    element(
        out,
        "Model",
        &[
            ("id", format!("vtkMRMLModelNode{}", m.key)),
            ("name", m.name.to_owned()),
            ("description", m.description.to_owned()),
            (
                "references",
                format!(
                    "display:{display};storage:{storage};transform:{};",
                    m.transform
                ),
            ),
        ],
    )?;
    Ok(())
}

/// A point list node with its display and storage nodes under `Reference` (the tags and
/// attributes of Slicer's vtkMRMLMarkupsFiducialNode, vtkMRMLMarkupsFiducialDisplayNode and
/// vtkMRMLMarkupsJsonStorageNode; the file is LPS, as navtwin's markups writer writes it).
fn fiducials(out: &mut Mrml, file: &str) -> std::io::Result<()> {
    let (node, display, storage) = (
        "vtkMRMLMarkupsFiducialNodeFiducials",
        "vtkMRMLMarkupsFiducialDisplayNodeFiducials",
        "vtkMRMLMarkupsJsonStorageNodeFiducials",
    );
    element(
        out,
        "MarkupsJsonStorage",
        &[
            ("id", storage.into()),
            ("name", "FiducialsStorage".into()),
            ("hideFromEditors", "true".into()),
            ("fileName", file.to_owned()),
            ("coordinateSystem", "LPS".into()),
        ],
    )?;
    element(
        out,
        "MarkupsFiducialDisplay",
        &[
            ("id", display.into()),
            ("name", "FiducialsDisplay".into()),
            ("hideFromEditors", "true".into()),
            ("visibility", "true".into()),
        ],
    )?;
    element(
        out,
        "MarkupsFiducial",
        &[
            ("id", node.into()),
            ("name", "Fiducials".into()),
            (
                "description",
                "the phantom's fiducials in M (its markups file's RAS)".into(),
            ),
            ("locked", "true".into()),
            (
                "references",
                format!(
                    "display:{display};storage:{storage};transform:{};",
                    id::REFERENCE
                ),
            ),
        ],
    )?;
    Ok(())
}

/// The scene: transforms, models, status node and connector (MRML, XML).
///
/// Written by quick-xml's [`Writer`] (an in-memory write: the `io::Result` is quick-xml's):
/// the declaration, then `<MRML>` with one element a line, each attribute on a line of its
/// own, and a final newline.
pub fn scene_xml(spec: &SceneSpec) -> std::io::Result<Vec<u8>> {
    let n = &spec.names;
    let identity = matrix_text(&Pose::identity());
    let mut out = Writer::new_with_indent(Vec::new(), b' ', 1);
    out.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))?;
    // Old-style version: Slicer 4.11, the first to read the models' SPACE header.
    let root =
        BytesStart::new("MRML").with_attributes([("version", "Slicer4.11.0"), ("userTags", "")]);
    out.write_event(Event::Start(root.borrow()))?;
    element(
        &mut out,
        "LinearTransform",
        &[
            ("id", id::REFERENCE.into()),
            ("name", n.reference.clone()),
            (
                "description",
                "R_T_M: the mock-up's model frame M in the robot base R, streamed by navtwin"
                    .into(),
            ),
            ("matrixTransformToParent", identity.clone()),
        ],
    )?;
    element(
        &mut out,
        "LinearTransform",
        &[
            ("id", id::CURRENT.into()),
            ("name", n.current.clone()),
            (
                "description",
                "R_T_F*F_T_tool: the end-effector's point now, streamed by navtwin".into(),
            ),
            ("matrixTransformToParent", identity),
        ],
    )?;
    element(
        &mut out,
        "TransformDisplayNode",
        &[
            ("id", id::TARGET_DISPLAY.into()),
            ("name", format!("{}Display", n.target)),
            ("hideFromEditors", "true".into()),
            ("visibility", "true".into()),
            ("EditorVisibility", "1".into()),
            ("EditorVisibility3D", "true".into()),
            ("EditorSliceIntersectionVisibility", "0".into()),
            ("EditorTranslationEnabled", "1".into()),
            ("EditorRotationEnabled", "1".into()),
            ("EditorScalingEnabled", "0".into()),
        ],
    )?;
    element(
        &mut out,
        "LinearTransform",
        &[
            ("id", id::TARGET.into()),
            ("name", n.target.clone()),
            (
                "description",
                "M_T_target: the target pose in the mock-up's frame, sent to navtwin".into(),
            ),
            ("matrixTransformToParent", matrix_text(&spec.m_t_target)),
            (
                "references",
                format!(
                    "display:{};transform:{};",
                    id::TARGET_DISPLAY,
                    id::REFERENCE
                ),
            ),
        ],
    )?;
    model(
        &mut out,
        &ModelNodes {
            key: spec.model.key,
            name: spec.model.key,
            file: &spec.model.file,
            transform: id::REFERENCE,
            rgb: [0.80, 0.82, 0.85],
            opacity: spec.model.opacity,
            description: &spec.model.description,
        },
    )?;
    if let Some(file) = &spec.model.fiducials_file {
        fiducials(&mut out, file)?;
    }
    model(
        &mut out,
        &ModelNodes {
            key: "EndEffectorCurrent",
            name: "EndEffectorCurrent",
            file: &spec.end_effector_file,
            transform: id::CURRENT,
            rgb: [0.95, 0.60, 0.20],
            opacity: 1.0,
            description: "the end-effector where the robot is (opaque)",
        },
    )?;
    model(
        &mut out,
        &ModelNodes {
            key: "EndEffectorTarget",
            name: "EndEffectorTarget",
            file: &spec.end_effector_file,
            transform: id::TARGET,
            rgb: [0.30, 0.80, 0.40],
            opacity: 0.5,
            description: "the end-effector at the target (half-transparent): move it",
        },
    )?;
    element(
        &mut out,
        "IGTLStatus",
        &[
            ("id", id::STATUS.into()),
            ("name", n.status.clone()),
            ("description", "STATUS messages of navtwin".into()),
        ],
    )?;
    element(
        &mut out,
        "Text",
        &[
            ("id", id::STATUS_TEXT.into()),
            ("name", n.status_text.clone()),
            (
                "description",
                "each STATUS of navtwin as text, CODE: message (a refusal's reason)".into(),
            ),
            ("text", String::new()),
        ],
    )?;
    if let Some(c) = &spec.connector {
        element(
            &mut out,
            "IGTLConnector",
            &[
                ("id", id::CONNECTOR.into()),
                ("name", "navtwin".into()),
                ("connectorType", "CLIENT".into()),
                ("serverHostname", c.host.clone()),
                ("serverPort", c.port.to_string()),
                ("persistent", "0".into()),
                ("state", "0".into()),
                ("restrictDeviceName", "0".into()),
                ("checkCRC", "1".into()),
                (
                    "references",
                    format!(
                        "incoming:{} {} {} {};outgoing:{};",
                        id::REFERENCE,
                        id::CURRENT,
                        id::STATUS,
                        id::STATUS_TEXT,
                        id::TARGET
                    ),
                ),
            ],
        )?;
    }
    out.write_event(Event::End(root.to_end()))?;
    let mut bytes = out.into_inner();
    bytes.push(b'\n');
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use navtwin_model::mockup::MockupVariant;

    fn volume(mesh: &TriMesh) -> f64 {
        mesh.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.vertices[i as usize].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn mockup_volume_is_the_block_and_towers() {
        let m = NominalMockup::cnc();
        let mesh = mockup_mesh(&m).unwrap();
        let towers: f64 = m.fiducials.iter().map(|f| 100.0 * f.z).sum();
        // Each mark: a cone on an inscribed polygon of the rim.
        let n = MARK_RIM_VERTICES as f64;
        let rim_area = n / 2.0 * MARK_RADIUS_MM.powi(2) * (2.0 * std::f64::consts::PI / n).sin();
        let marks = 36.0 * rim_area * MARK_DEPTH_MM / 3.0;
        let expected = 100.0 * 100.0 * 40.0 + towers - marks;
        assert!((volume(&mesh) - expected).abs() < 1e-7, "{}", volume(&mesh));
    }

    #[test]
    fn two_plane_prototype_is_refused() {
        let m = NominalMockup::new(MockupVariant::TwoPlaneGrid);
        assert!(matches!(mockup_mesh(&m), Err(SlicerSceneError::Invalid(_))));
    }

    #[test]
    fn end_effector_volume_is_its_parts() {
        let e = EndEffectorModel::of(&NavigationConfig::default());
        let mesh = end_effector_mesh(&e).unwrap();
        // Inscribed polygons: area n/2·r²·sin(2π/n).
        let n = e.segments as f64;
        let area = |r: f64| n / 2.0 * r * r * (2.0 * std::f64::consts::PI / n).sin();
        let expected = area(e.flange_radius_mm) * e.flange_thickness_mm
            + area(e.rod_radius_mm) * (e.tool_length_mm - e.point_length_mm)
            + area(e.rod_radius_mm) * e.point_length_mm / 3.0;
        assert!((volume(&mesh) - expected).abs() < 1e-6 * expected);
    }

    #[test]
    fn short_tool_is_refused() {
        let e = EndEffectorModel {
            tool_length_mm: 5.0,
            ..EndEffectorModel::of(&NavigationConfig::default())
        };
        assert!(end_effector_mesh(&e).is_err());
    }

    #[test]
    fn attribute_values_are_escaped() {
        let mut w = Writer::new_with_indent(Vec::new(), b' ', 1);
        element(&mut w, "Text", &[("name", "a<\"&'>".into())]).unwrap();
        let xml = String::from_utf8(w.into_inner()).unwrap();
        assert_eq!(xml, "<Text\n name=\"a&lt;&quot;&amp;&apos;&gt;\"></Text>");
    }

    #[test]
    fn a_phantom_scene_shows_its_grown_box_and_its_fiducials_or_is_refused_without_a_solid() {
        let d = tempfile::tempdir().unwrap();
        let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut cfg = LiveConfig::load(&workspace.join("config/live-sim.toml")).unwrap();
        let points = [
            Point3::new(10.0, 0.0, 0.0),
            Point3::new(40.0, 20.0, 5.0),
            Point3::new(0.0, 30.0, 15.0),
        ];
        let file = d.path().join("phantom.mrk.json");
        Markups::from_positions("p", &points)
            .write_mrk_json(&file)
            .unwrap();
        cfg.calibration.phantom = Some(file);
        cfg.calibration.phantom_margin_mm = Some(3.0);
        let out = d.path().join("scene");
        let files = write_scene(&out, &cfg).unwrap();
        assert_eq!(files.mockup, out.join(PHANTOM_STL));
        // The grown box: one block, 12 triangles, volume (40+6)·(30+6)·(15+6) mm³.
        assert_eq!(files.mockup_triangles, 12);
        let model = PhantomSource::model(PhantomSource::of(&cfg.calibration).as_ref()).unwrap();
        let solid = TriMesh::of_blocks(&model.blocks());
        assert!((volume(&solid) - 46.0 * 36.0 * 21.0).abs() < 1e-9);
        let written = std::fs::read(&files.mockup).unwrap();
        assert_eq!(
            written,
            stl_bytes(&solid, &format!("navtwin phantom solid in M, mm: {model}")).unwrap()
        );
        let shown = Markups::read(files.fiducials.as_ref().unwrap()).unwrap();
        assert_eq!(shown.positions(), points);
        let scene = std::fs::read_to_string(&files.scene).unwrap();
        for needle in [
            "<MarkupsFiducial",
            "fileName=\"fiducials.mrk.json\"",
            "fileName=\"phantom.stl\"",
            "the phantom phantom.mrk.json (its fiducials&apos; bounding box grown by 3 mm)",
        ] {
            assert!(scene.contains(needle), "{needle}: {scene}");
        }
        // The first target: above the phantom's first fiducial.
        let t = initial_target(&points).translation();
        assert_eq!(t, Vector3::new(10.0, 0.0, INITIAL_TARGET_STANDOFF_MM));
        // No margin, no solid: no scene.
        cfg.calibration.phantom_margin_mm = None;
        let e = write_scene(&d.path().join("bare"), &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("phantom_margin_mm"), "{e}");
    }
}
