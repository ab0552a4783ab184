//! The parts of the lab that really move, as rapier3d bodies: the mock-up a **dynamic body**
//! resting on its table (mass from the aluminium's density plus its mount and Mi, Coulomb
//! friction, gravity), Mi rigidly on it; the robot's links and the tool **kinematic** bodies
//! that follow the controller's set-points; the broken-off end-effector a dynamic body that
//! falls. rapier 0.36 (dimforge, <https://rapier.rs/docs/>: a velocity-based constraint
//! solver with soft contacts, Coulomb friction and warm-started impulses) is stepped at
//! `step_s` on the simulated clock; every tracker frame's exposure is a whole number of
//! steps, so the cameras see Mi where rapier put it at that instant ([`Physics::step_to`]
//! writes `W_T_M` into the world's [`SceneState`], which [`crate::world::WorldScene`]
//! films).
//!
//! **Contacts and breakaway.** The force of a contact between a robot part and the
//! mock-up is rapier's contact impulse over the step, `F = Σ impulse / dt`. The breakaway
//! rule of [`crate::world`] is kept on it: the navigation end-effector breaks off above its
//! `breakaway_n` (it becomes a dynamic body and falls; the world's state says
//! `tool_broken`), any force on a rigid part (a link, the apparatus) is a collision stop;
//! either stops the motion at that step ([`Physics::drive`] calls the controller's `stop`).
//! A scripted [`Nudge`] is an impulse at a time on the mock-up's centre of mass: a bumped
//! table or a patient's movement. [`Nudge::sliding`] sizes it for a slide of a given length
//! by Coulomb's law, `d = v₀² / (2 μ g)` with `v₀ = J / m`.
//!
//! **Units.** Millimetres and radians outside, as everywhere in navtwin; metres, kilograms
//! and seconds inside rapier (glam f32: ~0.1 µm at a metre), converted at this boundary.
//! rapier's `length_unit` is 0.1 (the parts are ~10 cm, not human-sized), so its contact
//! tolerances are a tenth of their defaults.

use crate::controller::{ContactEvent, SimRobot, TrajectoryHandle};
use crate::world::{SceneState, World, primitive_shape, tool_parts};
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
use navtwin_core::sync::lock;
use navtwin_core::{DeviceError, Pose};
use navtwin_model::kr6::Kr6;
use parry3d::shape::Shape;
use rapier3d::math::{Pose as RPose, Rotation as RRot, Vector as RVec};
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, Group, InteractionGroups, InteractionTestMode, PhysicsWorld,
    RigidBodyBuilder, RigidBodyHandle, RigidBodyType, SharedShape,
};
use std::sync::{Arc, Mutex};

/// How long the mock-up settles on its table before the clock starts (s).
const SETTLE_S: f64 = 1.0;

/// Metres per millimetre.
const M_PER_MM: f64 = 1e-3;

/// The collision groups: the table, the mock-up, the robot's links, the tool.
const TABLE: Group = Group::GROUP_1;
const MOCKUP: Group = Group::GROUP_2;
const LINKS: Group = Group::GROUP_3;
const TOOL: Group = Group::GROUP_4;

/// Why a physical world cannot be built or stepped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhysicsError {
    /// A setting outside its range.
    #[error("physics setting {name}: {reason}")]
    Invalid {
        /// The setting.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// A shape rapier is not given (only cuboids, cylinders, capsules and balls are).
    #[error("part {0}: shape not supported by the physics world")]
    Shape(String),
    /// The controller refused to stop after a contact.
    #[error("robot: {0}")]
    Robot(#[from] DeviceError),
}

/// The physical constants of the moving parts (twin choices, documented each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicsConfig {
    /// Physics step (s); a divisor of the tracker's 10 ms period keeps each exposure on a
    /// step. Default 2.5 ms (four steps a frame).
    pub step_s: f64,
    /// Density of the mock-up's solids (kg/m³): aluminium 6061, 2700.
    pub density_kg_m3: f64,
    /// Mass of the mobile mount, Mi's post and its spheres (kg), added at the mock-up's
    /// centre of mass: 0.25 (twin).
    pub mount_mass_kg: f64,
    /// Coulomb friction coefficient of the mock-up on its table (and of the tool):
    /// aluminium on a laminated bench, 0.35 (twin; handbook values 0.3–0.4).
    pub friction: f64,
    /// Mass of the navigation end-effector once it breaks off (kg): a printed rod, 0.03.
    pub tool_mass_kg: f64,
    /// Gravity (m/s²), along −z of W.
    pub gravity_m_s2: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            step_s: 0.0025,
            density_kg_m3: 2700.0,
            mount_mass_kg: 0.25,
            friction: 0.35,
            tool_mass_kg: 0.03,
            gravity_m_s2: 9.81,
        }
    }
}

impl PhysicsConfig {
    /// Refuses non-finite or non-positive values (friction may be 0).
    pub fn validate(&self) -> Result<(), PhysicsError> {
        let checks: [(&'static str, f64, bool); 6] = [
            (
                "step_s",
                self.step_s,
                self.step_s > 0.0 && self.step_s <= 0.02,
            ),
            (
                "density_kg_m3",
                self.density_kg_m3,
                self.density_kg_m3 > 0.0,
            ),
            (
                "mount_mass_kg",
                self.mount_mass_kg,
                self.mount_mass_kg >= 0.0,
            ),
            ("friction", self.friction, self.friction >= 0.0),
            ("tool_mass_kg", self.tool_mass_kg, self.tool_mass_kg > 0.0),
            ("gravity_m_s2", self.gravity_m_s2, self.gravity_m_s2 >= 0.0),
        ];
        for (name, v, ok) in checks {
            if !(v.is_finite() && ok) {
                return Err(PhysicsError::Invalid {
                    name,
                    reason: format!("{v} is out of range"),
                });
            }
        }
        Ok(())
    }
}

/// A scripted push on the mock-up: an impulse at a time, through its centre of mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nudge {
    /// When (s of simulated time).
    pub t_s: f64,
    /// The impulse (N·s) in W.
    pub impulse_n_s: Vector3<f64>,
}

impl Nudge {
    /// The nudge that slides a body of `mass_kg` by `distance_mm` along `direction_w`
    /// (horizontal) on a table of friction `friction` under `gravity_m_s2`: Coulomb
    /// sliding, `d = v₀² / (2 μ g)`, so `J = m √(2 μ g d)`. None for a zero direction or a
    /// non-finite or negative input.
    pub fn sliding(
        t_s: f64,
        direction_w: Vector3<f64>,
        distance_mm: f64,
        mass_kg: f64,
        friction: f64,
        gravity_m_s2: f64,
    ) -> Option<Self> {
        let dir = Vector3::new(direction_w.x, direction_w.y, 0.0).try_normalize(1e-12)?;
        let ok = [t_s, distance_mm, mass_kg, friction, gravity_m_s2]
            .iter()
            .all(|v| navtwin_core::finite::is_non_negative(*v));
        if !ok {
            return None;
        }
        let v0 = (2.0 * friction * gravity_m_s2 * distance_mm * M_PER_MM).sqrt();
        Some(Self {
            t_s,
            impulse_n_s: dir * (mass_kg * v0),
        })
    }
}

/// What a robot part is, for the breakaway rule.
struct PartInfo {
    name: String,
    stop_n: f64,
    breakable: bool,
    /// True for the tool's parts (no robot contact once it broke off).
    on_tool: bool,
    /// The part's shape in metres and where it sits on its body (for the contact point).
    shape: SharedShape,
}

/// The mock-up, the robot and the tool as rapier bodies on the world's clock.
pub struct Physics {
    world: PhysicsWorld,
    cfg: PhysicsConfig,
    mockup: RigidBodyHandle,
    links: Vec<(usize, RigidBodyHandle)>,
    tool: Option<RigidBodyHandle>,
    parts: Vec<(ColliderHandle, PartInfo)>,
    kr6: Arc<Kr6>,
    trajectory: TrajectoryHandle,
    state: Arc<Mutex<SceneState>>,
    steps: u64,
    nudges: Vec<Nudge>,
    applied: Vec<Nudge>,
    events: Vec<ContactEvent>,
    peak_force_n: f64,
}

/// A pose in mm to rapier's (metres, f32).
fn to_rapier(p: &Pose) -> RPose {
    let t = p.translation() * M_PER_MM;
    let q = p.iso.rotation.quaternion();
    RPose::from_parts(
        RVec::new(t.x as f32, t.y as f32, t.z as f32),
        RRot::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// rapier's pose (metres) in mm.
fn from_rapier(p: &RPose) -> Pose {
    let t = p.translation;
    let [x, y, z, w] = p.rotation.to_array();
    let rot = UnitQuaternion::new_normalize(Quaternion::new(
        f64::from(w),
        f64::from(x),
        f64::from(y),
        f64::from(z),
    ));
    Pose {
        iso: nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(
                f64::from(t.x) / M_PER_MM,
                f64::from(t.y) / M_PER_MM,
                f64::from(t.z) / M_PER_MM,
            ),
            rot,
        ),
    }
}

fn rvec(v: &Vector3<f64>) -> RVec {
    RVec::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A parry shape in mm as a rapier shape in metres.
fn scaled(shape: &dyn Shape) -> Option<SharedShape> {
    let s = M_PER_MM as f32;
    if let Some(c) = shape.as_cuboid() {
        let h = c.half_extents * s;
        Some(SharedShape::cuboid(h.x, h.y, h.z))
    } else if let Some(c) = shape.as_capsule() {
        Some(SharedShape::capsule(
            c.segment.a * s,
            c.segment.b * s,
            c.radius * s,
        ))
    } else if let Some(b) = shape.as_ball() {
        Some(SharedShape::ball(b.radius * s))
    } else {
        shape
            .as_cylinder()
            .map(|c| SharedShape::cylinder(c.half_height * s, c.radius * s))
    }
}

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

impl Physics {
    /// The physical world of `world` driven by `robot` (built with
    /// [`World::physical_robot`], and with `with_physical` for an as-built robot): the
    /// mock-up where the world's state has it, resting on a table under its base, the
    /// robot's links and the world's tool following the robot's trajectory.
    pub fn new(world: &World, robot: &SimRobot, cfg: PhysicsConfig) -> Result<Self, PhysicsError> {
        cfg.validate()?;
        let scene = world.scene();
        let st = lock(&scene.state).clone();
        let mut pw = PhysicsWorld {
            gravity: RVec::new(0.0, 0.0, -(cfg.gravity_m_s2 as f32)),
            ..PhysicsWorld::default()
        };
        pw.integration_parameters.dt = cfg.step_s as f32;
        pw.integration_parameters.length_unit = 0.1;
        let friction = cfg.friction as f32;
        let mockup = &scene.mockup;
        // The table: its top under the base block's bottom face.
        let base = mockup
            .nominal
            .blocks
            .first()
            .ok_or_else(|| PhysicsError::Invalid {
                name: "mockup",
                reason: "the mock-up has no blocks".into(),
            })?;
        let bottom_m = base.center - Vector3::new(0.0, 0.0, base.half_extents.z);
        let bottom_w = st.w_t_m.transform_point(&bottom_m);
        let table_half = Vector3::new(400.0, 400.0, 20.0);
        let table_pose = Pose::from_translation(bottom_w.coords - Vector3::new(0.0, 0.0, 20.0));
        let h = table_half * M_PER_MM;
        pw.insert(
            RigidBodyBuilder::fixed().pose(to_rapier(&table_pose)),
            ColliderBuilder::cuboid(h.x as f32, h.y as f32, h.z as f32)
                .friction(friction)
                .collision_groups(groups(TABLE, Group::ALL)),
        );
        // The mock-up: its blocks, in M, one collider each on one body (a compound of
        // them loses deep contacts of a thin capsule with a tower in parry 0.31).
        let mockup_body = pw.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_rapier(&st.w_t_m))
                .can_sleep(false),
        );
        for b in &mockup.nominal.blocks {
            let h = b.half_extents * M_PER_MM;
            pw.insert_collider(
                ColliderBuilder::cuboid(h.x as f32, h.y as f32, h.z as f32)
                    .position(to_rapier(&Pose::from_translation(b.center.coords)))
                    .density(cfg.density_kg_m3 as f32)
                    .friction(friction)
                    .collision_groups(groups(MOCKUP, Group::ALL)),
                Some(mockup_body),
            );
        }
        // The mount, Mi's post and spheres: a point mass at Mi that touches nothing.
        pw.insert_collider(
            ColliderBuilder::ball(0.005)
                .position(to_rapier(&mockup.nominal.m_t_mi))
                .mass(cfg.mount_mass_kg as f32)
                .collision_groups(groups(MOCKUP, Group::NONE)),
            Some(mockup_body),
        );
        let kr6: Arc<Kr6> = Arc::new(robot.physical().clone());
        let sample = robot.trajectory().at(0.0);
        let link_poses = kr6.link_poses(&sample.joints);
        let physical = st.w_t_r * Pose::from_translation(sample.offset_mm);
        let mut parts = Vec::new();
        let mut links = Vec::new();
        for (link, link_pose) in link_poses.iter().enumerate().skip(1) {
            let shapes = kr6
                .collisions
                .iter()
                .filter(|c| c.link == link)
                .collect::<Vec<_>>();
            if shapes.is_empty() {
                continue;
            }
            let body = pw.insert_body(
                RigidBodyBuilder::kinematic_position_based()
                    .pose(to_rapier(&(physical * *link_pose))),
            );
            for c in shapes {
                let (shape, fix) = primitive_shape(&c.primitive);
                let name = format!("robot link {link}");
                let s = scaled(shape.as_ref()).ok_or_else(|| PhysicsError::Shape(name.clone()))?;
                let handle = pw.insert_collider(
                    ColliderBuilder::new(s.clone())
                        .position(to_rapier(&(c.origin * fix)))
                        .collision_groups(groups(LINKS, MOCKUP)),
                    Some(body),
                );
                parts.push((
                    handle,
                    PartInfo {
                        name,
                        stop_n: 0.0,
                        breakable: false,
                        on_tool: false,
                        shape: s,
                    },
                ));
            }
            links.push((link, body));
        }
        let tool_solids = tool_parts(&st.tool);
        let tool = if tool_solids.is_empty() {
            None
        } else {
            let w_t_f = physical * link_poses[6] * kr6.l6_t_f;
            let body = pw
                .insert_body(RigidBodyBuilder::kinematic_position_based().pose(to_rapier(&w_t_f)));
            let mass = cfg.tool_mass_kg as f32 / tool_solids.len() as f32;
            for p in tool_solids {
                let s =
                    scaled(p.shape.as_ref()).ok_or_else(|| PhysicsError::Shape(p.name.clone()))?;
                let handle = pw.insert_collider(
                    ColliderBuilder::new(s.clone())
                        .position(to_rapier(&p.frame_t_shape))
                        .mass(mass)
                        .friction(friction)
                        .collision_groups(groups(TOOL, TABLE | MOCKUP)),
                    Some(body),
                );
                parts.push((
                    handle,
                    PartInfo {
                        name: p.name,
                        stop_n: p.stop_n,
                        breakable: p.breakable,
                        on_tool: true,
                        shape: s,
                    },
                ));
            }
            Some(body)
        };
        let mut physics = Self {
            world: pw,
            cfg,
            mockup: mockup_body,
            links,
            tool,
            parts,
            kr6,
            trajectory: robot.trajectory(),
            state: scene.state,
            steps: 0,
            nudges: Vec::new(),
            applied: Vec::new(),
            events: Vec::new(),
            peak_force_n: 0.0,
        };
        physics.settle();
        Ok(physics)
    }

    /// Lets the mock-up settle on its table before the clock starts: rapier's soft contacts
    /// let it sink ≈0.1 mm in the first 0.5 s; Mi sinks with it, so nothing measured
    /// through Mi notices. The clock is then set to 0.
    fn settle(&mut self) {
        self.follow_robot(0.0);
        let steps = (SETTLE_S / self.cfg.step_s).ceil() as u64;
        for _ in 0..steps {
            self.world.step();
        }
        if let Some(b) = self.world.bodies.get_mut(self.mockup) {
            b.set_linvel(RVec::ZERO, false);
            b.set_angvel(RVec::ZERO, false);
        }
        let w_t_m = self.w_t_m();
        lock(&self.state).w_t_m = w_t_m;
    }

    /// The settings.
    pub fn config(&self) -> &PhysicsConfig {
        &self.cfg
    }

    /// The physics clock (s): a whole number of steps.
    pub fn now_s(&self) -> f64 {
        self.steps as f64 * self.cfg.step_s
    }

    /// The mock-up's mass with its mount (kg).
    pub fn mockup_mass_kg(&self) -> f64 {
        self.world
            .bodies
            .get(self.mockup)
            .map_or(0.0, |b| f64::from(b.mass()))
    }

    /// `W_T_M` where rapier has the mock-up now (mm).
    pub fn w_t_m(&self) -> Pose {
        self.world
            .bodies
            .get(self.mockup)
            .map_or_else(|| lock(&self.state).w_t_m, |b| from_rapier(b.position()))
    }

    /// The mock-up's speed now (mm/s, its centre of mass).
    pub fn mockup_speed_mm_s(&self) -> f64 {
        self.world
            .bodies
            .get(self.mockup)
            .map_or(0.0, |b| f64::from(b.linvel().length()) / M_PER_MM)
    }

    /// Where the broken-off end-effector is (`W_T_F` of its flange face, mm), once broken.
    pub fn broken_tool_w(&self) -> Option<Pose> {
        let tool = self.world.bodies.get(self.tool?)?;
        tool.is_dynamic().then(|| from_rapier(tool.position()))
    }

    /// Schedules a nudge (applied at the first step at or after its time).
    pub fn nudge(&mut self, nudge: Nudge) {
        self.nudges.push(nudge);
        self.nudges.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    }

    /// [`Nudge::sliding`] with this world's mock-up mass, friction and gravity.
    pub fn sliding_nudge(
        &self,
        t_s: f64,
        direction_w: Vector3<f64>,
        distance_mm: f64,
    ) -> Option<Nudge> {
        Nudge::sliding(
            t_s,
            direction_w,
            distance_mm,
            self.mockup_mass_kg(),
            self.cfg.friction,
            self.cfg.gravity_m_s2,
        )
    }

    /// The nudges applied so far.
    pub fn applied_nudges(&self) -> &[Nudge] {
        &self.applied
    }

    /// Every contact of a robot part with the mock-up so far (per [`Self::step_to`] call and
    /// part, the hardest one or the one that stopped the motion).
    pub fn events(&self) -> &[ContactEvent] {
        &self.events
    }

    /// The largest contact force a robot part has put on the mock-up so far (N).
    pub fn peak_force_n(&self) -> f64 {
        self.peak_force_n
    }

    /// Moves the kinematic bodies to the robot's set-point at `t_s`.
    fn follow_robot(&mut self, t_s: f64) {
        let w_t_r = lock(&self.state).w_t_r;
        let s = self.trajectory.at(t_s);
        let poses = self.kr6.link_poses(&s.joints);
        let physical = w_t_r * Pose::from_translation(s.offset_mm);
        for &(link, body) in &self.links {
            if let (Some(b), Some(p)) = (self.world.bodies.get_mut(body), poses.get(link)) {
                b.set_next_kinematic_position(to_rapier(&(physical * *p)));
            }
        }
        if let Some(b) = self.tool.and_then(|t| self.world.bodies.get_mut(t))
            && b.is_kinematic()
            && let Some(l6) = poses.get(6)
        {
            b.set_next_kinematic_position(to_rapier(&(physical * *l6 * self.kr6.l6_t_f)));
        }
    }

    /// The contact of robot part `k` with the mock-up in the last step, if it pushed.
    fn part_contact(&self, k: usize, t_s: f64) -> Option<ContactEvent> {
        let (handle, info) = self.parts.get(k)?;
        let mut impulse = 0.0f32;
        let mut hardest: Option<(f32, ColliderHandle)> = None;
        for pair in self.world.narrow_phase.contact_pairs_with(*handle) {
            let other = if pair.collider1 == *handle {
                pair.collider2
            } else {
                pair.collider1
            };
            let on_mockup = self
                .world
                .colliders
                .get(other)
                .and_then(|c| c.parent())
                .is_some_and(|p| p == self.mockup);
            if !on_mockup {
                continue;
            }
            let i = pair.total_impulse_magnitude();
            impulse += i;
            if hardest.is_none_or(|(h, _)| i > h) {
                hardest = Some((i, other));
            }
        }
        let force = f64::from(impulse) / self.cfg.step_s;
        if !navtwin_core::finite::is_positive(force) {
            return None;
        }
        let part = self.world.colliders.get(*handle)?;
        let block = self.world.colliders.get(hardest?.1)?;
        let c = parry3d::query::contact(
            part.position(),
            info.shape.as_ref(),
            block.position(),
            block.shape(),
            0.0,
        )
        .ok()
        .flatten();
        let (depth, mid) = c.map_or((0.0, part.position().translation), |c| {
            (f64::from(-c.dist).max(0.0), (c.point1 + c.point2) * 0.5)
        });
        let mid_w = Point3::new(
            f64::from(mid.x) / M_PER_MM,
            f64::from(mid.y) / M_PER_MM,
            f64::from(mid.z) / M_PER_MM,
        );
        let w_t_r = lock(&self.state).w_t_r;
        let stop = force > info.stop_n;
        Some(ContactEvent {
            t_s,
            point_r: w_t_r.inverse() * mid_w,
            depth_mm: depth / M_PER_MM,
            force_n: force,
            what: format!("{} pushing the mock-up", info.name),
            stopped: stop,
            breakaway: info.breakable && stop,
        })
    }

    /// Breaks the end-effector off: its body turns dynamic and falls.
    fn break_tool(&mut self) {
        if let Some(b) = self.tool.and_then(|t| self.world.bodies.get_mut(t)) {
            b.set_body_type(RigidBodyType::Dynamic, true);
        }
        lock(&self.state).tool_broken = true;
    }

    /// Steps rapier up to `t_s` (the last whole step at or before it), the robot's parts
    /// following its trajectory, nudges applied when due, and writes `W_T_M` into the
    /// world's state. Stops early, at the step's time, when a contact stopped the motion (a
    /// breakaway or a collision stop): returns that time, or None when `t_s` was reached.
    /// A `t_s` before the clock (or not finite) steps nothing.
    pub fn step_to(&mut self, t_s: f64) -> Option<f64> {
        let mut stopped = None;
        let mut hardest: Vec<Option<ContactEvent>> = vec![None; self.parts.len()];
        if t_s.is_finite() {
            let target = (t_s / self.cfg.step_s + 1e-6).floor().max(0.0) as u64;
            while self.steps < target {
                let t = (self.steps + 1) as f64 * self.cfg.step_s;
                self.follow_robot(t);
                while let Some(n) = self.nudges.first().copied().filter(|n| n.t_s <= t) {
                    self.nudges.remove(0);
                    if let Some(b) = self.world.bodies.get_mut(self.mockup) {
                        b.apply_impulse(rvec(&n.impulse_n_s), true);
                    }
                    self.applied.push(n);
                }
                self.world.step();
                self.steps += 1;
                let broken = lock(&self.state).tool_broken;
                #[allow(clippy::needless_range_loop)] // part_contact borrows self
                for k in 0..self.parts.len() {
                    if broken && self.parts[k].1.on_tool {
                        continue;
                    }
                    let Some(c) = self.part_contact(k, t) else {
                        continue;
                    };
                    self.peak_force_n = self.peak_force_n.max(c.force_n);
                    let stop = c.stopped;
                    let harder = hardest[k].as_ref().is_none_or(|h| c.force_n > h.force_n);
                    if stop || harder {
                        hardest[k] = Some(c.clone());
                    }
                    if stop && stopped.is_none() {
                        if c.breakaway {
                            self.break_tool();
                        }
                        stopped = Some(t);
                    }
                }
                if stopped.is_some() {
                    break;
                }
            }
        }
        self.events.extend(hardest.into_iter().flatten());
        let w_t_m = self.w_t_m();
        lock(&self.state).w_t_m = w_t_m;
        stopped
    }

    /// Steps to `t_s` with the controller on the same clock: a contact that stops the
    /// motion stops `robot` at that step (the KRC4's collision stop, latched: commands are
    /// refused until acknowledged), then stepping goes on; the robot's clock ends at `t_s`.
    /// Returns the times at which it was stopped.
    pub fn drive(&mut self, robot: &mut SimRobot, t_s: f64) -> Result<Vec<f64>, PhysicsError> {
        let mut stops = Vec::new();
        while let Some(t) = self.step_to(t_s) {
            robot.advance_to(t);
            robot.contact_stop();
            stops.push(t);
        }
        robot.advance_to(t_s);
        Ok(stops)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::ControllerConfig;
    use crate::mockup::Mockup;
    use crate::scene::{Sphere, SphereScene};
    use crate::world::WorldConfig;
    use nalgebra::Rotation3;
    use navtwin_core::DeviceErrorKind;
    use navtwin_core::{CartesianTarget, Joints, MotionCommand, Robot};
    use navtwin_model::tools::{FlangeTool, NavigationTip};

    fn home() -> Joints {
        [0.0, -90.0, 90.0, 0.0, 0.0, 0.0].map(f64::to_radians)
    }

    fn setup(lin_speed_mm_s: f64) -> (World, SimRobot, Physics) {
        let cfg = WorldConfig {
            tool: FlangeTool::Navigation(NavigationTip::default()),
            ..WorldConfig::default()
        };
        let world = World::new(cfg, Mockup::cnc(7), home()).unwrap();
        let ctl = ControllerConfig {
            repeatability_mm: 0.0,
            lin_speed_mm_s,
            ..ControllerConfig::default()
        };
        let robot = world.physical_robot(ctl, home()).unwrap();
        let physics = Physics::new(&world, &robot, PhysicsConfig::default()).unwrap();
        (world, robot, physics)
    }

    /// Flange pose putting the point at `tip_w` (W = R here), pointing straight down.
    fn tip_at(tip_w: Point3<f64>) -> CartesianTarget {
        let down = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
        CartesianTarget {
            r_t_f: Pose::from_parts(down, tip_w.coords + Vector3::new(0.0, 0.0, 100.0)),
            status: None,
            turn: None,
        }
    }

    fn mi_centroid(world: &World, t_s: f64) -> Point3<f64> {
        let mut s: Vec<Sphere> = Vec::new();
        world.scene().spheres_at(t_s, &mut s);
        let n = world.mockup().nominal.marker.spheres.len();
        let sum = s[..n]
            .iter()
            .fold(Vector3::zeros(), |a, x| a + x.center.coords);
        Point3::from(sum / n as f64)
    }

    #[test]
    fn the_mockup_rests_on_its_table() {
        let (world, _robot, mut physics) = setup(250.0);
        let start = world.state().w_t_m;
        let mass = physics.mockup_mass_kg();
        // 100 x 100 x 40 mm base plus the 36 towers, aluminium, and the 0.25 kg mount.
        assert!((1.4..1.8).contains(&mass), "{mass} kg");
        assert_eq!(physics.step_to(2.0), None);
        let (angle, dist) = start.distance(&world.state().w_t_m);
        // Settled before the clock started, it then stays put to a micrometre (a tenth of
        // the tracker's per-frame noise) and does not turn.
        assert!(dist < 1e-3 && angle < 1e-5, "{dist} mm, {angle} rad");
        assert!(physics.events().is_empty());
    }

    #[test]
    fn a_nudge_slides_the_mockup_and_the_cameras_see_mi_there() {
        let (world, _robot, mut physics) = setup(250.0);
        physics.step_to(0.2);
        let before = world.state().w_t_m;
        let mi_before = mi_centroid(&world, 0.2);
        let n = physics
            .sliding_nudge(0.5, Vector3::new(1.0, 1.0, 0.0), 5.0)
            .unwrap();
        physics.nudge(n);
        physics.step_to(0.49);
        assert!(before.distance(&world.state().w_t_m).1 < 1e-3);
        physics.step_to(2.0);
        assert!(physics.mockup_speed_mm_s() < 0.1);
        let after = world.state().w_t_m;
        let moved = after.translation() - before.translation();
        // Coulomb sliding gives 5 mm; rapier's friction cone and the block's rocking give
        // it within ±40 % (our tolerance on the sizing, the study reports the true slide).
        assert!((3.0..7.0).contains(&moved.norm()), "{moved:?}");
        assert!(
            moved
                .normalize()
                .dot(&Vector3::new(1.0, 1.0, 0.0).normalize())
                > 0.99
        );
        assert_eq!(physics.applied_nudges(), &[n]);
        let mi_moved = mi_centroid(&world, 2.0) - mi_before;
        // Mi rides rigidly on the block: within the block's small turn over Mi's lever.
        assert!((mi_moved - moved).norm() < 0.3, "{mi_moved:?} vs {moved:?}");
    }

    #[test]
    fn a_robot_push_moves_the_mockup_with_a_contact_force_below_breakaway() {
        let (world, mut robot, mut physics) = setup(10.0);
        let w_t_m = world.state().w_t_m;
        // Beside tower (1, 1) (x 0..10 mm in M), 5 mm below its 19 mm top.
        let start = w_t_m.transform_point(&Point3::new(-10.0, 5.0, 14.0));
        robot.command(&MotionCommand::Ptp(tip_at(start))).unwrap();
        let t0 = robot.motion_end_s();
        physics.drive(&mut robot, t0).unwrap();
        assert!(physics.events().is_empty(), "{:?}", physics.events());
        let push = w_t_m.transform_point(&Point3::new(5.0, 5.0, 14.0));
        robot.command(&MotionCommand::Lin(tip_at(push))).unwrap();
        let t1 = robot.motion_end_s() + 0.5;
        let stops = physics.drive(&mut robot, t1).unwrap();
        assert!(stops.is_empty(), "{:?}", physics.events());
        let moved = world.state().w_t_m.translation() - w_t_m.translation();
        // The point went 15 mm, 10 of them free: the block is pushed ~5 mm along +x
        // (less the tip's 0.5 mm radius; friction keeps it from sliding on).
        assert!((3.5..6.0).contains(&moved.x), "{moved:?}");
        let peak = physics.peak_force_n();
        // It takes at least the friction μ m g to push it, and stays below breakaway.
        let friction_n = 0.35 * physics.mockup_mass_kg() * 9.81;
        assert!(peak > 0.8 * friction_n && peak < 30.0, "{peak} N");
        let ev = physics.events();
        assert!(
            ev.iter()
                .all(|e| !e.stopped && e.what.contains("end-effector"))
        );
        assert!(!world.state().tool_broken);
    }

    #[test]
    fn pressing_into_the_mockup_breaks_the_end_effector_off_as_a_free_body() {
        let (world, mut robot, mut physics) = setup(50.0);
        let w_t_m = world.state().w_t_m;
        let fid = w_t_m.transform_point(&world.mockup().fiducials[0]);
        robot
            .command(&MotionCommand::Ptp(tip_at(
                fid + Vector3::new(0.0, 0.0, 10.0),
            )))
            .unwrap();
        let t0 = robot.motion_end_s();
        physics.drive(&mut robot, t0).unwrap();
        robot
            .command(&MotionCommand::Lin(tip_at(
                fid - Vector3::new(0.0, 0.0, 10.0),
            )))
            .unwrap();
        let t1 = robot.motion_end_s();
        let stops = physics.drive(&mut robot, t1).unwrap();
        assert_eq!(stops.len(), 1, "{:?}", physics.events());
        let ev = physics.events().iter().find(|e| e.breakaway).unwrap();
        assert!(ev.stopped && ev.force_n > 30.0, "{ev:?}");
        assert!(world.state().tool_broken);
        let at_break = physics.broken_tool_w().unwrap();
        // The stop is latched: no motion until the operator acknowledges it.
        assert!(robot.halted());
        let back = MotionCommand::Lin(tip_at(fid + Vector3::new(0.0, 0.0, 50.0)));
        assert!(matches!(robot.command(&back), Err(ref e) if e.kind() == DeviceErrorKind::Refused));
        robot.acknowledge();
        // The robot backs off 50 mm; the broken part stays behind, under gravity.
        robot
            .command(&MotionCommand::Lin(tip_at(
                fid + Vector3::new(0.0, 0.0, 50.0),
            )))
            .unwrap();
        let t2 = robot.motion_end_s() + 1.0;
        physics.drive(&mut robot, t2).unwrap();
        let left = physics.broken_tool_w().unwrap();
        let flange = world.scene().w_t_f(t2);
        assert!((flange.translation() - left.translation()).norm() > 40.0);
        // Nothing holds it up but the mock-up it stands on: it does not rise.
        assert!(left.translation().z <= at_break.translation().z + 0.1);
    }
}
