//! The lab as one world: the KR6 on its base, the tool on its flange, the mock-up, a
//! hand-held pointer; the spheres the cameras see at any simulated time ([`SphereScene`]);
//! and contacts between the moving parts and the mock-up, queried with parry3d.
//!
//! **Contact model (penalty).** rapier reports no contact force between a kinematic and a
//! fixed body, so the reaction is modelled as a spring: F = k · d, with d the penetration
//! depth parry3d reports between the two solids and k the stiffness of the part that
//! yields (the navigation end-effector's print and mount; Hunt & Crossley 1975 without the
//! damping term). Above the end-effector's breakaway force the part breaks off and the
//! motion stops at that set-point. Robot links and other tools are taken as rigid: a
//! contact of theirs is a collision, F = k_rigid · d, and the controller stops at once
//! (the KRC4's collision detection). Geometry is converted to parry's f32 in the mock-up
//! frame M (coordinates ≤ a few hundred mm, so f32 keeps ~0.1 µm).
//!
//! **Why parry3d queries and not a rapier pipeline.** Every body here is kinematic or
//! fixed: rapier would integrate nothing and gives no force for such pairs; its narrow
//! phase may also recycle a pair's manifolds while the relative pose drifts less than a
//! threshold, which blurs the sub-millimetre depths the penalty model needs. So each
//! set-point is checked with parry3d's exact contact query (rapier's own geometry layer),
//! with a per-part and whole-mock-up AABB cull. When the mock-up itself moves (a bumped
//! table, a patient), [`crate::physics`] makes it a rapier dynamic body and takes the
//! contacts from rapier's solver instead ([`World::physical_robot`]).

use crate::controller::{
    ContactEvent, ControllerConfig, MotionGuard, Sample, SimRobot, TrajectoryHandle,
};
use crate::mockup::Mockup;
use crate::scene::{Sphere, SphereScene};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use navtwin_core::sync::lock;
use navtwin_core::{DeviceError, Joints, Pose};
use navtwin_model::ik::Kr6Ik;
use navtwin_model::kr6::{Kr6, Primitive, RobotModelError};
use navtwin_model::tools::{FlangeTool, Pointer};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::math::{Pose as PPose, Rot3, Vector as PVec};
use parry3d::shape::{Ball, Capsule, Cuboid, Cylinder, Shape};
use std::sync::{Arc, Mutex};

/// Stiffness taken for rigid parts (robot links, apparatus, fixture) (N/mm).
pub const RIGID_STIFFNESS_N_PER_MM: f64 = 1000.0;

/// The part of the scene that scenarios change while the robot moves.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneState {
    /// `W_T_R`: the robot base in the world.
    pub w_t_r: Pose,
    /// `W_T_M`: the mock-up in the world.
    pub w_t_m: Pose,
    /// What is on the flange.
    pub tool: FlangeTool,
    /// The hand-held pointer's pose `W_T_I`, when it is in the scene.
    pub hand_pointer: Option<Pose>,
    /// The hand-held pointer's geometry.
    pub pointer: Pointer,
    /// True once the navigation end-effector broke off.
    pub tool_broken: bool,
}

/// Where the parts of the world are at the start.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    /// `W_T_R`.
    pub w_t_r: Pose,
    /// `W_T_M`.
    pub w_t_m: Pose,
    /// Tool on the flange.
    pub tool: FlangeTool,
}

impl Default for WorldConfig {
    /// Robot base at the world origin; the mock-up 550 mm in front of it, 200 mm up, on a
    /// table the robot reaches from above.
    fn default() -> Self {
        Self {
            w_t_r: Pose::identity(),
            w_t_m: Pose::from_translation(Vector3::new(500.0, -50.0, 200.0)),
            tool: FlangeTool::None,
        }
    }
}

fn to_parry(p: &Pose) -> PPose {
    let t = p.translation();
    let q = p.iso.rotation.quaternion();
    PPose::from_parts(
        PVec::new(t.x as f32, t.y as f32, t.z as f32),
        Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

fn from_parry(v: PVec) -> Point3<f64> {
    Point3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// A solid attached to a moving frame: `frame_T_shape` and the parry shape (mm).
pub(crate) struct Part {
    pub(crate) name: String,
    pub(crate) frame_t_shape: Pose,
    pub(crate) shape: Box<dyn Shape>,
    stiffness_n_per_mm: f64,
    pub(crate) stop_n: f64,
    pub(crate) breakable: bool,
}

/// parry's cylinder lies along Y; URDF's along Z: turn Y onto Z.
fn y_to_z() -> Pose {
    Pose {
        iso: nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        ),
    }
}

pub(crate) fn primitive_shape(p: &Primitive) -> (Box<dyn Shape>, Pose) {
    match *p {
        Primitive::Cuboid { half_extents: h } => (
            Box::new(Cuboid::new(PVec::new(h.x as f32, h.y as f32, h.z as f32))),
            Pose::identity(),
        ),
        Primitive::Cylinder {
            radius,
            half_height,
        } => (
            Box::new(Cylinder::new(half_height as f32, radius as f32)),
            y_to_z(),
        ),
        Primitive::Capsule {
            radius,
            half_height,
        } => (
            Box::new(Capsule::new_z(half_height as f32, radius as f32)),
            Pose::identity(),
        ),
        Primitive::Ball { radius } => (Box::new(Ball::new(radius as f32)), Pose::identity()),
    }
}

/// A rigid capsule from z0 to z1 on the flange Z axis.
fn axial_capsule(name: &str, z0: f64, z1: f64, radius: f64) -> Part {
    Part {
        name: name.into(),
        frame_t_shape: Pose::from_translation(Vector3::new(0.0, 0.0, 0.5 * (z0 + z1))),
        shape: Box::new(Capsule::new_z(
            (0.5 * (z1 - z0)).abs() as f32,
            radius as f32,
        )),
        stiffness_n_per_mm: RIGID_STIFFNESS_N_PER_MM,
        stop_n: 0.0,
        breakable: false,
    }
}

/// The solids of a tool, in F.
pub(crate) fn tool_parts(tool: &FlangeTool) -> Vec<Part> {
    match tool {
        FlangeTool::None => Vec::new(),
        FlangeTool::Apparatus(a) => vec![
            axial_capsule("apparatus rod", 0.0, a.true_length_mm, a.rod_radius_mm),
            Part {
                name: "apparatus sphere".into(),
                frame_t_shape: Pose::from_translation(a.f_p_p().coords),
                shape: Box::new(Ball::new(a.sphere_radius_mm as f32)),
                stiffness_n_per_mm: RIGID_STIFFNESS_N_PER_MM,
                stop_n: 0.0,
                breakable: false,
            },
        ],
        FlangeTool::SpinFixture(f) => vec![axial_capsule(
            "pointer shaft",
            0.0,
            f.tip_from_flange_mm,
            f.pointer.shaft_radius_mm,
        )],
        FlangeTool::Navigation(n) => {
            // A 10 mm needle ends in the point; the rod holds it. Both yield with the part.
            let needle = 10.0;
            let breakable = |p: Part| Part {
                stiffness_n_per_mm: n.stiffness_n_per_mm,
                stop_n: n.breakaway_n,
                breakable: true,
                ..p
            };
            vec![
                breakable(axial_capsule(
                    "end-effector point",
                    n.length_mm - needle,
                    n.length_mm - n.tip_radius_mm,
                    n.tip_radius_mm,
                )),
                breakable(axial_capsule(
                    "end-effector rod",
                    0.0,
                    n.length_mm - needle - n.rod_radius_mm,
                    n.rod_radius_mm,
                )),
            ]
        }
    }
}

/// The collision model: robot link solids, the mock-up's blocks (in M), the shared state.
struct Collider {
    kr6: Arc<Kr6>,
    links: Vec<(usize, Part)>,
    blocks: Vec<(String, PPose, Cuboid, Aabb)>,
    bounds: Aabb,
    state: Arc<Mutex<SceneState>>,
}

impl Collider {
    fn new(kr6: Arc<Kr6>, mockup: &Mockup, state: Arc<Mutex<SceneState>>) -> Self {
        let links = kr6
            .collisions
            .iter()
            .filter(|s| s.link > 0)
            .map(|s| {
                let (shape, fix) = primitive_shape(&s.primitive);
                (
                    s.link,
                    Part {
                        name: format!("robot link {}", s.link),
                        frame_t_shape: s.origin * fix,
                        shape,
                        stiffness_n_per_mm: RIGID_STIFFNESS_N_PER_MM,
                        stop_n: 0.0,
                        breakable: false,
                    },
                )
            })
            .collect();
        let blocks = mockup
            .nominal
            .blocks
            .iter()
            .map(|b| {
                let name = match b.tower {
                    Some((x, y)) => format!("mock-up tower ({x}, {y})"),
                    None => "mock-up base".to_string(),
                };
                let h = b.half_extents;
                let pose = to_parry(&Pose::from_translation(b.center.coords));
                let cuboid = Cuboid::new(PVec::new(h.x as f32, h.y as f32, h.z as f32));
                let aabb = cuboid.compute_aabb(&pose);
                (name, pose, cuboid, aabb)
            })
            .collect::<Vec<_>>();
        let bounds = blocks
            .iter()
            .map(|b| b.3)
            .reduce(|a, b| a.merged(&b))
            .unwrap_or_else(Aabb::new_invalid);
        Self {
            kr6,
            links,
            blocks,
            bounds,
            state,
        }
    }

    /// The deepest contact of any moving part with the mock-up at `q`.
    fn contact(&self, q: &Joints, t_s: f64) -> Option<ContactEvent> {
        let st = lock(&self.state).clone();
        let m_t_r = st.w_t_m.inverse() * st.w_t_r;
        let links = self.kr6.link_poses(q);
        let m_t_f = m_t_r * links[6] * self.kr6.l6_t_f;
        let tool = if st.tool_broken {
            Vec::new()
        } else {
            tool_parts(&st.tool)
        };
        let moving = self
            .links
            .iter()
            .map(|(l, p)| (m_t_r * links[*l], p))
            .chain(tool.iter().map(|p| (m_t_f, p)));
        let mut best: Option<ContactEvent> = None;
        for (m_t_frame, part) in moving {
            let pose = to_parry(&(m_t_frame * part.frame_t_shape));
            let aabb = part.shape.compute_aabb(&pose);
            if !aabb.intersects(&self.bounds) {
                continue;
            }
            for (name, bpose, cuboid, block_aabb) in &self.blocks {
                if !aabb.intersects(block_aabb) {
                    continue;
                }
                let Ok(Some(c)) =
                    parry3d::query::contact(&pose, part.shape.as_ref(), bpose, cuboid, 0.0)
                else {
                    continue;
                };
                if c.dist >= 0.0 {
                    continue;
                }
                let depth = -(c.dist as f64);
                if best.as_ref().is_some_and(|b| b.depth_mm >= depth) {
                    continue;
                }
                let force = part.stiffness_n_per_mm * depth;
                let mid = from_parry((c.point1 + c.point2) * 0.5);
                best = Some(ContactEvent {
                    t_s,
                    point_r: m_t_r.inverse() * mid,
                    depth_mm: depth,
                    force_n: force,
                    what: format!("{} against {name}", part.name),
                    stopped: force > part.stop_n,
                    breakaway: part.breakable && force > part.stop_n,
                });
            }
        }
        if best.as_ref().is_some_and(|b| b.breakaway) {
            lock(&self.state).tool_broken = true;
        }
        best
    }
}

struct Guard(Arc<Collider>);

impl MotionGuard for Guard {
    fn contact(&self, q: &Joints, t_s: f64) -> Option<ContactEvent> {
        self.0.contact(q, t_s)
    }
}

/// The world: robot model, mock-up, shared scene state and robot trajectory.
pub struct World {
    kr6: Arc<Kr6>,
    ik: Arc<Kr6Ik>,
    mockup: Arc<Mockup>,
    state: Arc<Mutex<SceneState>>,
    trajectory: TrajectoryHandle,
    collider: Arc<Collider>,
}

/// What the cameras look at: a cheap, `Send + Sync` handle on the world's moving state.
#[derive(Debug, Clone)]
pub struct WorldScene {
    pub(crate) kr6: Arc<Kr6>,
    pub(crate) mockup: Arc<Mockup>,
    pub(crate) state: Arc<Mutex<SceneState>>,
    pub(crate) trajectory: TrajectoryHandle,
}

impl World {
    /// A world with the bundled KR6 at rest at `q0` (the trajectory starts there).
    pub fn new(cfg: WorldConfig, mockup: Mockup, q0: Joints) -> Result<Self, RobotModelError> {
        let kr6 = Arc::new(Kr6::load()?);
        let ik = Arc::new(Kr6Ik::new(&kr6)?);
        let state = Arc::new(Mutex::new(SceneState {
            w_t_r: cfg.w_t_r,
            w_t_m: cfg.w_t_m,
            tool: cfg.tool,
            hand_pointer: None,
            pointer: Pointer::default(),
            tool_broken: false,
        }));
        let collider = Arc::new(Collider::new(kr6.clone(), &mockup, state.clone()));
        Ok(Self {
            kr6,
            ik,
            mockup: Arc::new(mockup),
            state,
            trajectory: TrajectoryHandle::at_rest(q0),
            collider,
        })
    }

    /// The robot controller driving this world's KR6 (contacts watched). Its clock starts
    /// at 0 and the trajectory is reset to `q0`.
    pub fn robot(&self, cfg: ControllerConfig, q0: Joints) -> Result<SimRobot, DeviceError> {
        let mut r = SimRobot::new(
            self.kr6.clone(),
            self.ik.clone(),
            cfg,
            q0,
            self.trajectory.clone(),
        )?;
        r.set_guard(Box::new(Guard(self.collider.clone())));
        Ok(r)
    }

    /// The robot controller without the penalty guard, for a world whose contacts rapier
    /// computes while it steps ([`crate::physics::Physics`]: the mock-up a dynamic body).
    /// Its clock starts at 0 and the trajectory is reset to `q0`.
    pub fn physical_robot(
        &self,
        cfg: ControllerConfig,
        q0: Joints,
    ) -> Result<SimRobot, DeviceError> {
        SimRobot::new(
            self.kr6.clone(),
            self.ik.clone(),
            cfg,
            q0,
            self.trajectory.clone(),
        )
    }

    /// The sphere source for the optical tracker.
    pub fn scene(&self) -> WorldScene {
        WorldScene {
            kr6: self.kr6.clone(),
            mockup: self.mockup.clone(),
            state: self.state.clone(),
            trajectory: self.trajectory.clone(),
        }
    }

    /// The robot model.
    pub fn kr6(&self) -> &Kr6 {
        &self.kr6
    }

    /// The IK solver.
    pub fn ik(&self) -> &Kr6Ik {
        &self.ik
    }

    /// The mock-up.
    pub fn mockup(&self) -> &Mockup {
        &self.mockup
    }

    /// A copy of the scene state.
    pub fn state(&self) -> SceneState {
        lock(&self.state).clone()
    }

    /// Changes the scene state (move the mock-up, hold the pointer, swap tools…).
    pub fn update(&self, f: impl FnOnce(&mut SceneState)) {
        f(&mut lock(&self.state));
    }

    /// The manufactured fiducials in the world frame W (mm).
    pub fn fiducials_w(&self) -> Vec<Point3<f64>> {
        let w_t_m = lock(&self.state).w_t_m;
        self.mockup.fiducials.iter().map(|p| w_t_m * *p).collect()
    }

    /// The deepest contact with the mock-up if the robot stood at `q` (no motion, no state change
    /// except a breakaway marking the end-effector broken).
    pub fn contact_at(&self, q: &Joints) -> Option<ContactEvent> {
        self.collider.contact(q, 0.0)
    }
}

impl WorldScene {
    /// `W_T_F` of the physical flange at `t_s` (commanded pose plus repeatability error).
    pub fn w_t_f(&self, t_s: f64) -> Pose {
        let w_t_r = lock(&self.state).w_t_r;
        let s = self.trajectory.at(t_s);
        w_t_r * Pose::from_translation(s.offset_mm) * self.kr6.fk(&s.joints)
    }

    /// Every visual primitive of the robot at `t_s` with its pose `W_T_shape` (for drawing).
    pub fn robot_visuals_at(&self, t_s: f64) -> Vec<(Pose, Primitive)> {
        let w_t_r = lock(&self.state).w_t_r;
        let s = self.trajectory.at(t_s);
        let links = self.kr6.link_poses(&s.joints);
        let physical = w_t_r * Pose::from_translation(s.offset_mm);
        self.kr6
            .visuals
            .iter()
            .map(|v| (physical * links[v.link] * v.origin, v.primitive))
            .collect()
    }

    /// The set-point in force at `t_s` (joints and repeatability offset).
    pub fn robot_at(&self, t_s: f64) -> Sample {
        self.trajectory.at(t_s)
    }
}

impl SphereScene for WorldScene {
    fn spheres_at(&self, t_s: f64, out: &mut Vec<Sphere>) {
        let st = lock(&self.state).clone();
        let mut push = |center: Point3<f64>, radius_mm: f64| out.push(Sphere { center, radius_mm });
        let marker = &self.mockup.nominal.marker;
        for c in marker.spheres_in(&(st.w_t_m * self.mockup.nominal.m_t_mi)) {
            push(c, marker.sphere_radius_mm);
        }
        if let Some(w_t_i) = st.hand_pointer {
            for c in st.pointer.marker.spheres_in(&w_t_i) {
                push(c, st.pointer.marker.sphere_radius_mm);
            }
        }
        match &st.tool {
            FlangeTool::Apparatus(a) => push(self.w_t_f(t_s) * a.f_p_p(), a.sphere_radius_mm),
            FlangeTool::SpinFixture(f) => {
                let w_t_i = self.w_t_f(t_s) * f.f_t_i();
                for c in f.pointer.marker.spheres_in(&w_t_i) {
                    push(c, f.pointer.marker.sphere_radius_mm);
                }
            }
            FlangeTool::None | FlangeTool::Navigation(_) => {}
        }
    }
}
