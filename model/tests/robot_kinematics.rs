//! KR6 R900 sixx kinematics: FK check values, IK round trips on every branch, Status/Turn,
//! singularities and refusals.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used)]

use nalgebra::Vector3;
use navtwin_core::seeded::SeededRng;
use navtwin_core::{CartesianTarget, Joints, Pose};
use navtwin_model::ik::{IkError, Kr6Ik};
use navtwin_model::kr6::Kr6;
use rand::{RngExt, SeedableRng};

fn deg(q: [f64; 6]) -> Joints {
    q.map(f64::to_radians)
}

fn model() -> (Kr6, Kr6Ik) {
    let kr6 = Kr6::load().expect("bundled URDF loads");
    let ik = Kr6Ik::new(&kr6).expect("KR6 is an OPW chain");
    (kr6, ik)
}

#[test]
fn fk_check_values() {
    let (kr6, _) = model();
    let zero = kr6.fk(&[0.0; 6]);
    assert!((zero.translation() - Vector3::new(980.0, 0.0, 435.0)).norm() < 1e-9);
    let home = kr6.fk(&deg([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])).to_kuka();
    assert!((home.x - 525.0).abs() < 1e-9 && home.y.abs() < 1e-9 && (home.z - 890.0).abs() < 1e-9);
    assert!(home.a.abs() < 1e-6 && (home.b - 90.0).abs() < 1e-6 && home.c.abs() < 1e-6);
    // Flange Z points along base +X at the zero pose ("Z out of the flange").
    let z = zero.rotation_matrix().column(2).into_owned();
    assert!((z - Vector3::x()).norm() < 1e-12);
}

#[test]
fn limits_and_speeds_from_urdf() {
    let (kr6, ik) = model();
    let lim: Vec<(f64, f64)> = kr6
        .joints
        .iter()
        .map(|j| (j.lower.to_degrees(), j.upper.to_degrees()))
        .collect();
    let want = [
        (-170.0, 170.0),
        (-190.0, 45.0),
        (-120.0, 156.0),
        (-185.0, 185.0),
        (-120.0, 120.0),
        (-350.0, 350.0),
    ];
    for (g, w) in lim.iter().zip(want) {
        assert!(
            (g.0 - w.0).abs() < 1e-9 && (g.1 - w.1).abs() < 1e-9,
            "{g:?} vs {w:?}"
        );
    }
    let speeds = [360.0, 300.0, 360.0, 381.0, 388.0, 615.0];
    for (j, v) in kr6.joints.iter().zip(speeds) {
        assert!((j.max_speed.to_degrees() - v).abs() < 1e-9);
    }
    let p = ik.opw();
    for (g, w) in [
        (p.a1, 25.0),
        (p.a2, -35.0),
        (p.b, 0.0),
        (p.c1, 400.0),
        (p.c2, 455.0),
        (p.c3, 420.0),
        (p.c4, 80.0),
    ] {
        assert!((g - w).abs() < 1e-9, "OPW parameter {g} vs {w}");
    }
}

#[test]
fn home_status_and_turn() {
    let (kr6, ik) = model();
    let home = deg([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
    let e6 = ik.e6pos(&kr6, &home);
    assert_eq!((e6.status, e6.turn), (2, 2));
    let flipped = deg([0.0, -90.0, 90.0, 0.0, -30.0, 0.0]);
    assert_eq!(ik.status(&kr6, &flipped) & 4, 4);
    let back = ik.joints_of(&kr6, &e6, &[0.0; 6]).unwrap();
    assert!(back.iter().zip(&home).all(|(a, b)| (a - b).abs() < 1e-9));
}

fn random_joints(rng: &mut SeededRng, kr6: &Kr6) -> Joints {
    std::array::from_fn(|i| {
        let j = &kr6.joints[i];
        // Stay 5° inside the limits and away from A5 = 0 so the pose is not singular.
        let lo = j.lower + 0.09;
        let hi = j.upper - 0.09;
        let mut v = lo + (hi - lo) * rng.random::<f64>();
        if i == 4 && v.abs() < 0.1 {
            v += 0.2;
        }
        v
    })
}

#[test]
fn ik_round_trips_on_every_branch() {
    let (kr6, ik) = model();
    let mut rng = SeededRng::seed_from_u64(4);
    let mut checked = 0;
    let mut statuses = std::collections::BTreeSet::new();
    for _ in 0..300 {
        let q0 = random_joints(&mut rng, &kr6);
        let target = kr6.fk(&q0);
        let sols = ik
            .solve(&target, &q0)
            .expect("a pose reached by FK is solvable");
        // The generating configuration is among the solutions.
        assert!(
            sols.iter()
                .any(|s| s.joints.iter().zip(&q0).all(|(a, b)| (a - b).abs() < 1e-7)),
            "q0 {q0:?} not among {} solutions",
            sols.len()
        );
        for s in &sols {
            kr6.check_limits(&s.joints)
                .expect("solutions respect limits");
            let p = kr6.fk(&s.joints);
            let (ang, dist) = p.distance(&target);
            assert!(dist <= 1e-9, "position error {dist} mm on S{}", s.status);
            assert!(ang <= 1e-9, "orientation error {ang} rad");
            assert_eq!(s.status, ik.status(&kr6, &s.joints));
            assert_eq!(s.turn, Kr6Ik::turn(&s.joints));
            statuses.insert(s.status);
            checked += 1;
        }
    }
    assert!(checked > 600, "only {checked} solutions checked");
    assert_eq!(
        statuses.len(),
        8,
        "all eight Status branches met: {statuses:?}"
    );
}

#[test]
fn status_and_turn_select_unique_solution() {
    let (kr6, ik) = model();
    let mut rng = SeededRng::seed_from_u64(44);
    for _ in 0..100 {
        let q0 = random_joints(&mut rng, &kr6);
        let e6 = ik.e6pos(&kr6, &q0);
        let q = ik.joints_of(&kr6, &e6, &[0.0; 6]).unwrap();
        assert!(
            q.iter().zip(&q0).all(|(a, b)| (a - b).abs() < 1e-7),
            "{q:?} vs {q0:?}"
        );
    }
}

#[test]
fn singularities_reported_not_nan() {
    let (kr6, ik) = model();
    // A5 = 0: wrist singular.
    let q = deg([10.0, -80.0, 100.0, 30.0, 0.0, 20.0]);
    let sols = ik.solve(&kr6.fk(&q), &q).unwrap();
    assert!(sols.iter().all(|s| s.joints.iter().all(|v| v.is_finite())));
    let same_arm: Vec<_> = sols.iter().filter(|s| s.joints[4].abs() < 1e-6).collect();
    assert!(!same_arm.is_empty() && same_arm.iter().all(|s| s.singular.wrist));
    for s in &sols {
        assert!(kr6.fk(&s.joints).distance(&kr6.fk(&q)).1 < 1e-9);
    }
    // Wrist centre on the A1 axis: flange straight up above it.
    let r_t_f = Pose::from_kuka(&navtwin_core::KukaPose {
        x: 0.0,
        y: 0.0,
        z: 1100.0,
        a: 0.0,
        b: 0.0,
        c: 0.0,
    })
    .unwrap();
    let sols = ik.solve(&r_t_f, &[0.0; 6]).unwrap();
    assert!(
        sols.iter()
            .all(|s| s.singular.shoulder && s.joints.iter().all(|v| v.is_finite()))
    );
    assert!(
        sols.iter()
            .all(|s| kr6.fk(&s.joints).distance(&r_t_f).1 < 1e-9)
    );
    // Stretched elbow: A3 at φ.
    let phi = ik.elbow_stretched_a3();
    let q = [0.3, -0.7, phi, 0.2, 0.5, 0.1];
    let sols = ik.solve(&kr6.fk(&q), &q).unwrap();
    assert!(sols.iter().any(|s| s.singular.elbow));
    assert!(sols.iter().all(|s| s.joints.iter().all(|v| v.is_finite())));
}

#[test]
fn refuses_out_of_reach_and_limits() {
    let (kr6, ik) = model();
    let far = Pose::from_translation(Vector3::new(2000.0, 0.0, 400.0));
    assert!(matches!(
        ik.solve(&far, &[0.0; 6]),
        Err(IkError::OutOfReach { .. })
    ));
    // Reachable in space but only behind the robot with A1 beyond ±170°: refused by limits.
    let behind = kr6.fk(&deg([0.0, -90.0, 90.0, 0.0, 45.0, 0.0]));
    let turned = Pose::from_parts(
        nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
        Vector3::zeros(),
    ) * behind;
    let r = ik.choose(
        &kr6,
        &CartesianTarget {
            r_t_f: turned,
            status: Some(2),
            turn: None,
        },
        &[0.0; 6],
    );
    assert!(r.is_err(), "{r:?}");
    let nan = Pose::from_translation(Vector3::new(f64::NAN, 0.0, 0.0));
    assert!(matches!(ik.solve(&nan, &[0.0; 6]), Err(IkError::NonFinite)));
    assert!(
        kr6.check_limits(&deg([0.0, 50.0, 0.0, 0.0, 0.0, 0.0]))
            .is_err()
    );
}
