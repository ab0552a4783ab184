//! The world around the KR6: tools, mock-up, contacts and breakaway, the sphere scene the
//! tracker sees, and the controller's motions and refusals.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::marker_design::MarkerDesignRules;
use navtwin_core::{CartesianTarget, DeviceErrorKind, Joints, MotionCommand, Pose, Robot};
use navtwin_model::mockup::{CNC_TOLERANCE_MM, HEIGHTS_MM, MockupVariant, TOWER_CENTRES_MM};
use navtwin_model::tools::{Apparatus, FlangeTool, MarkerLayout, NavigationTip, SpinFixture};
use navtwin_sim::controller::ControllerConfig;
use navtwin_sim::mockup::Mockup;
use navtwin_sim::scene::SphereScene;
use navtwin_sim::world::{World, WorldConfig};

const HOME: [f64; 6] = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];

fn home() -> Joints {
    HOME.map(f64::to_radians)
}

fn world(tool: FlangeTool) -> World {
    let cfg = WorldConfig {
        tool,
        ..WorldConfig::default()
    };
    World::new(cfg, Mockup::cnc(7), home()).unwrap()
}

/// Flange pose putting the navigation point at `tip_w` (W = R here), pointing straight down.
fn flange_for_tip(tip_w: Point3<f64>, length: f64) -> Pose {
    let down = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    Pose::from_parts(down, tip_w.coords + Vector3::new(0.0, 0.0, length))
}

#[test]
fn fiducials_match_table_6_1() {
    let m = Mockup::cnc(3);
    assert_eq!(m.fiducials.len(), 36);
    for (xr, row) in HEIGHTS_MM.iter().enumerate() {
        for (yr, h) in row.iter().enumerate() {
            let nominal = m.nominal.fiducials[xr * 6 + yr];
            assert_eq!(
                nominal,
                Point3::new(TOWER_CENTRES_MM[xr], TOWER_CENTRES_MM[yr], *h)
            );
            let made = m.fiducials[xr * 6 + yr];
            assert!((made - nominal).amax() <= CNC_TOLERANCE_MM);
        }
    }
    // Spot values straight from the thesis table (x rank 4, y rank 1 is 4 mm; 2,3 is 28).
    assert_eq!(m.nominal.fiducials[3 * 6].z, 4.0);
    assert_eq!(m.nominal.fiducials[6 + 2].z, 28.0);
    // The draw is seeded: same seed, same part; another seed, another part.
    assert_eq!(Mockup::cnc(3).fiducials, m.fiducials);
    assert_ne!(Mockup::cnc(4).fiducials, m.fiducials);
    let mesh = m.nominal.mesh();
    assert_eq!(mesh.triangles.len(), 12 * 37);
    assert!(
        mesh.triangles
            .iter()
            .flatten()
            .all(|&i| (i as usize) < mesh.vertices.len())
    );
}

#[test]
fn prototypes() {
    let grid = Mockup::new(MockupVariant::TwoPlaneGrid, 0.0, 0);
    assert_eq!(grid.fiducials.len(), 242);
    assert!(grid.fiducials.iter().all(|p| p.z == 0.0 || p.y == 0.0));
    let printed = Mockup::new(
        MockupVariant::PrintedTowers {
            youngs_modulus_mpa: 2000.0,
        },
        0.05,
        0,
    );
    let push = Vector3::new(5.0, 0.0, -2.0);
    let tall = printed
        .nominal
        .fiducials
        .iter()
        .position(|p| p.z == 29.0)
        .unwrap();
    let bent = printed.fiducial_under_load(tall, &push).unwrap();
    // 29³ / (3 · 2000 · 833.3) mm/N · 5 N ≈ 0.024 mm along the push.
    let expect = 29f64.powi(3) / (3.0 * 2000.0 * 1e4 / 12.0) * 5.0;
    assert!(((bent - printed.fiducials[tall]).x - expect).abs() < 1e-12);
    let cnc = Mockup::cnc(0);
    assert_eq!(
        cnc.fiducial_under_load(tall, &push),
        Some(cnc.fiducials[tall])
    );
}

#[test]
fn marker_layouts_follow_design_rules() {
    let rules = MarkerDesignRules::default();
    let (i, mi) = (MarkerLayout::pointer(), MarkerLayout::mockup());
    for m in [&i, &mi] {
        let report = rules.check_marker(&m.spheres).unwrap();
        assert!(report.is_valid(), "{}: {:?}", m.name, report.violations);
        let c = m.spheres.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / 4.0;
        assert!(c.norm() < 1e-12, "origin at the centroid");
    }
    assert!(
        rules
            .check_pair(&i.spheres, &mi.spheres)
            .unwrap()
            .distinguishable()
    );
}

#[test]
fn spin_fixture_puts_shaft_on_a6() {
    let f = SpinFixture::default();
    let f_t_u = f.f_t_i() * f.pointer.i_t_u();
    assert!((f_t_u.translation() - Vector3::new(0.0, 0.0, f.tip_from_flange_mm)).norm() < 1e-12);
    let axis_f = f.f_t_i().rotation_matrix() * f.pointer.shaft_axis_i();
    assert!(
        (axis_f + Vector3::z()).norm() < 1e-12,
        "shaft runs back along −Z_F"
    );
}

#[test]
fn navigation_tip_contact_and_clearance() {
    let tip = NavigationTip::default();
    let w = world(FlangeTool::Navigation(tip));
    let fid = w.fiducials_w()[3 * 6 + 3];
    let solve = |p: Point3<f64>| {
        let t = CartesianTarget {
            r_t_f: flange_for_tip(p, tip.length_mm),
            status: None,
            turn: None,
        };
        w.ik().choose(w.kr6(), &t, &home()).unwrap().joints
    };
    assert!(
        w.contact_at(&solve(fid + Vector3::new(0.0, 0.0, 1.0)))
            .is_none()
    );
    let c = w
        .contact_at(&solve(fid - Vector3::new(0.0, 0.0, 2.0)))
        .expect("contact at 2 mm");
    assert!((c.depth_mm - 2.0).abs() < 1e-3, "depth {}", c.depth_mm);
    assert!((c.force_n - 2.0 * tip.stiffness_n_per_mm).abs() < 0.01);
    assert!(c.what.contains("tower (4, 4)"), "{}", c.what);
    assert!((c.point_r - fid).norm() < 2.5);
    assert!(!c.breakaway && !w.state().tool_broken);
}

#[test]
fn breakaway_stops_the_motion() {
    let tip = NavigationTip::default();
    let w = world(FlangeTool::Navigation(tip));
    let mut robot = w.robot(ControllerConfig::default(), home()).unwrap();
    let fid = w.fiducials_w()[0];
    let above = flange_for_tip(fid + Vector3::new(0.0, 0.0, 20.0), tip.length_mm);
    robot
        .command(&MotionCommand::Ptp(CartesianTarget {
            r_t_f: above,
            status: None,
            turn: None,
        }))
        .unwrap();
    robot.wait_idle(10.0).unwrap();
    assert!(robot.events().is_empty());
    let into = flange_for_tip(fid - Vector3::new(0.0, 0.0, 10.0), tip.length_mm);
    robot
        .command(&MotionCommand::Lin(CartesianTarget {
            r_t_f: into,
            status: None,
            turn: None,
        }))
        .unwrap();
    let st = robot.wait_idle(10.0).unwrap();
    let ev = robot.events().last().expect("an event").clone();
    assert!(ev.breakaway && ev.stopped, "{ev:?}");
    assert!(
        ev.force_n > tip.breakaway_n && ev.force_n < tip.breakaway_n + 10.0,
        "{ev:?}"
    );
    // Stopped within one cycle's travel past the breakaway depth, far short of 10 mm.
    let reached = st.r_t_f * Point3::new(0.0, 0.0, tip.length_mm);
    let depth = fid.z - reached.z;
    // (The contact is against the nominal tower top; the fiducial is off by ≤ 1 µm.)
    assert!(
        (depth - ev.depth_mm).abs() < 2e-3,
        "{depth} vs {}",
        ev.depth_mm
    );
    assert!(
        depth < tip.breakaway_n / tip.stiffness_n_per_mm + 1.0,
        "{depth}"
    );
    assert!(w.state().tool_broken && robot.halted());
    let r = robot.command(&MotionCommand::PtpJoints(home()));
    assert!(matches!(r, Err(ref e) if e.kind() == DeviceErrorKind::Refused));
    robot.acknowledge();
    robot.command(&MotionCommand::PtpJoints(home())).unwrap();
}

#[test]
fn tracker_sees_the_apparatus_where_the_robot_is() {
    let app = Apparatus::default();
    let w = world(FlangeTool::Apparatus(app));
    let scene = w.scene();
    fn needs_send<T: Send + Sync + Clone + 'static>(_: &T) {}
    needs_send(&scene);
    let mut robot = w
        .robot(
            ControllerConfig {
                seed: 9,
                ..Default::default()
            },
            home(),
        )
        .unwrap();
    let goal: Joints = [0.4, -1.3, 1.5, 0.2, 0.6, -0.3];
    robot.command(&MotionCommand::PtpJoints(goal)).unwrap();
    let end = robot.wait_idle(10.0).unwrap();
    assert!(!end.moving && end.time_s >= w.kr6().min_move_time(&home(), &goal));
    let mut spheres = Vec::new();
    scene.spheres_at(end.time_s + 0.5, &mut spheres);
    assert_eq!(spheres.len(), 5, "4 of Mi + the apparatus");
    let p = spheres.last().unwrap();
    let nominal = w.kr6().fk(&goal) * Point3::new(0.0, 0.0, app.true_length_mm);
    let err = (p.center - nominal).norm();
    // The repeatability is a 1σ Gaussian per axis (0.03 mm): the offset's length follows a
    // χ with 3 degrees of freedom, beyond 5σ with probability 1.6e-5.
    let five_sigma = 5.0 * ControllerConfig::default().repeatability_mm;
    assert!(err <= five_sigma && err > 0.0, "repeatability error {err}");
    assert_eq!(p.radius_mm, app.sphere_radius_mm);
    // Half-way the sphere is somewhere between start and goal, not at either.
    spheres.clear();
    scene.spheres_at(end.time_s / 2.0, &mut spheres);
    let start = w.kr6().fk(&home()) * Point3::new(0.0, 0.0, app.true_length_mm);
    let mid = spheres.last().unwrap().center;
    assert!((mid - start).norm() > 10.0 && (mid - nominal).norm() > 10.0);
    // The drawn robot follows too: link 6's visual sits on the flange at the end.
    let visuals = scene.robot_visuals_at(end.time_s);
    assert_eq!(visuals.len(), w.kr6().visuals.len());
    let l6 = w.kr6().visuals.iter().position(|v| v.link == 6).unwrap();
    let l6_pose = w.kr6().link_poses(&goal)[6] * w.kr6().visuals[l6].origin;
    assert!((visuals[l6].0.translation() - l6_pose.translation()).norm() <= five_sigma);
    // Mi spheres sit at W_T_M · M_T_Mi.
    let m = w.mockup();
    let w_t_mi = w.state().w_t_m * m.nominal.m_t_mi;
    for (s, d) in spheres.iter().zip(&m.nominal.marker.spheres) {
        assert!((s.center - w_t_mi * *d).norm() < 1e-9);
    }
}

#[test]
fn ptp_respects_speed_limits_and_lin_is_straight() {
    let w = world(FlangeTool::None);
    let cfg = ControllerConfig {
        repeatability_mm: 0.0,
        ..Default::default()
    };
    let mut robot = w.robot(cfg, home()).unwrap();
    let goal: Joints = [1.2, -1.0, 1.0, 2.0, -0.8, 3.0];
    robot.command(&MotionCommand::PtpJoints(goal)).unwrap();
    let st = robot.wait_idle(10.0).unwrap();
    assert!(
        st.joints
            .iter()
            .zip(&goal)
            .all(|(a, b)| (a - b).abs() < 1e-12)
    );
    let stream = robot.joint_stream(0.0, st.time_s);
    let min_time = w.kr6().min_move_time(&home(), &goal);
    assert!(st.time_s >= min_time);
    let mut prev = home();
    for s in &stream {
        for (k, j) in w.kr6().joints.iter().enumerate() {
            let v = (s.joints[k] - prev[k]).abs() / cfg.cycle_s;
            assert!(v <= j.max_speed * (1.0 + 1e-9), "A{} at {v} rad/s", k + 1);
        }
        prev = s.joints;
    }
    // LIN: every set-point's flange lies on the segment.
    let p0 = w.kr6().fk(&goal);
    let p1 = Pose::from_translation(Vector3::new(-150.0, 80.0, 60.0)) * p0;
    robot
        .command(&MotionCommand::Lin(CartesianTarget {
            r_t_f: p1,
            status: None,
            turn: None,
        }))
        .unwrap();
    let t0 = robot.now_s();
    let st = robot.wait_idle(10.0).unwrap();
    assert!(st.r_t_f.distance(&p1).1 < 1e-9);
    let (a, b) = (p0.translation(), p1.translation());
    for s in robot.joint_stream(t0, st.time_s) {
        let p = w.kr6().fk(&s.joints).translation();
        let off_line = (p - a).cross(&(b - a)).norm() / (b - a).norm();
        assert!(off_line < 1e-6, "{off_line} mm off the line");
    }
    assert!(st.time_s - t0 >= (b - a).norm() / cfg.lin_speed_mm_s);
}

#[test]
fn refusals_carry_the_reason() {
    let w = world(FlangeTool::None);
    let mut robot = w.robot(ControllerConfig::default(), home()).unwrap();
    let bad = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    match robot.command(&MotionCommand::PtpJoints(bad)) {
        Err(r) if r.kind() == DeviceErrorKind::Refused => {
            assert!(r.context().contains("A2"), "{r}")
        }
        other => panic!("{other:?}"),
    }
    let far = Pose::from_translation(Vector3::new(1500.0, 0.0, 400.0));
    match robot.command(&MotionCommand::Ptp(CartesianTarget {
        r_t_f: far,
        status: None,
        turn: None,
    })) {
        Err(r) if r.kind() == DeviceErrorKind::Refused => {
            assert!(r.context().contains("out of reach"), "{r}")
        }
        other => panic!("{other:?}"),
    }
    match robot.command(&MotionCommand::Lin(CartesianTarget {
        r_t_f: far,
        status: None,
        turn: None,
    })) {
        Err(r) if r.kind() == DeviceErrorKind::Refused => {
            assert!(r.context().contains("LIN"), "{r}")
        }
        other => panic!("{other:?}"),
    }
    // A long move with a short timeout times out and leaves the robot moving.
    robot
        .command(&MotionCommand::PtpJoints([2.5, -1.0, 1.0, 0.0, 0.5, 0.0]))
        .unwrap();
    assert!(matches!(
        robot.wait_idle(0.05),
        Err(ref e) if e.kind() == DeviceErrorKind::Timeout
    ));
    assert!(robot.state().unwrap().moving);
    robot.stop().unwrap();
    let held = robot.state().unwrap();
    robot.advance(1.0);
    let later = robot.state().unwrap();
    assert!(!later.moving && later.joints == held.joints);
}

#[test]
fn lin_through_the_wrist_singularity_is_refused() {
    let w = world(FlangeTool::None);
    let start = [0.0, -1.2, 1.4, 0.0, 0.5, 0.0];
    let mut robot = w.robot(ControllerConfig::default(), start).unwrap();
    // Same arm, A5 mirrored: the straight path turns the flange through A5 = 0.
    let goal = w.kr6().fk(&[0.0, -1.2, 1.4, 0.0, -0.5, 0.0]);
    let lin = MotionCommand::Lin(CartesianTarget {
        r_t_f: goal,
        status: None,
        turn: None,
    });
    match robot.command(&lin) {
        Err(r) if r.kind() == DeviceErrorKind::Refused => {
            assert!(r.context().contains("LIN"), "{r}")
        }
        other => panic!("{other:?}"),
    }
    // PTP gets there (joint interpolation does not care).
    let ptp = MotionCommand::Ptp(CartesianTarget {
        r_t_f: goal,
        status: Some(2 | 4),
        turn: None,
    });
    robot.command(&ptp).unwrap();
    let st = robot.wait_idle(10.0).unwrap();
    assert!(st.r_t_f.distance(&goal).1 < 1e-9);
}

#[test]
fn the_speed_scale_slows_ptp_and_lin_alike() {
    let w = world(FlangeTool::None);
    let cfg = ControllerConfig {
        repeatability_mm: 0.0,
        ..Default::default()
    };
    // (PTP, LIN) durations of the same two motions from home.
    let durations = |scale: f64| {
        let mut robot = w.robot(cfg, home()).unwrap();
        robot.speed_scale().set(scale).unwrap();
        let goal: Joints = [1.2, -1.0, 1.0, 2.0, -0.8, 3.0];
        robot.command(&MotionCommand::PtpJoints(goal)).unwrap();
        let ptp = robot.wait_idle(60.0).unwrap().time_s;
        let p1 = Pose::from_translation(Vector3::new(-150.0, 80.0, 60.0)) * w.kr6().fk(&goal);
        robot
            .command(&MotionCommand::Lin(CartesianTarget {
                r_t_f: p1,
                status: None,
                turn: None,
            }))
            .unwrap();
        let lin = robot.wait_idle(60.0).unwrap().time_s - ptp;
        (ptp, lin)
    };
    let (full, slow) = (durations(1.0), durations(0.3));
    // Both profiles are the motion at speed plus one ramp (0.2 s), in whole 12 ms cycles:
    // at 30 % the part at speed lasts 1/0.3 as long, to a cycle or two.
    for (f, s) in [(full.0, slow.0), (full.1, slow.1)] {
        let expected = (f - cfg.ramp_s) / 0.3 + cfg.ramp_s;
        assert!(
            (s - expected).abs() < 3.0 * cfg.cycle_s,
            "{s} s vs {expected} s"
        );
    }
    let robot = w.robot(cfg, home()).unwrap();
    assert!(robot.speed_scale().set(0.0).is_err());
    assert!(robot.speed_scale().set(f64::NAN).is_err());
    assert!(robot.speed_scale().set(1.5).is_err());
}
