//! Cost of the rapier step per tracker frame (sim::physics): the mock-up resting on its
//! table with the KR6 and the navigation end-effector following a motion, four 2.5 ms steps
//! per 10 ms frame; and the same frame while the end-effector pushes the mock-up.

// A bench: its setup unwraps (clippy.toml covers #[test] only).
#![allow(clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::{CartesianTarget, MotionCommand, Pose, Robot};
use navtwin_model::tools::{FlangeTool, NavigationTip};
use navtwin_sim::controller::ControllerConfig;
use navtwin_sim::mockup::Mockup;
use navtwin_sim::physics::{Physics, PhysicsConfig};
use navtwin_sim::world::{World, WorldConfig};
use std::hint::black_box;

fn tip_at(tip_w: Point3<f64>) -> MotionCommand {
    let down = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    MotionCommand::Lin(CartesianTarget {
        r_t_f: Pose::from_parts(down, tip_w.coords + Vector3::new(0.0, 0.0, 100.0)),
        status: None,
        turn: None,
    })
}

/// A world whose robot pushes tower (1, 1) of the mock-up along +x at 10 mm/s from `t0`.
fn pushing() -> (World, navtwin_sim::controller::SimRobot, Physics) {
    let q = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0].map(f64::to_radians);
    let cfg = WorldConfig {
        tool: FlangeTool::Navigation(NavigationTip::default()),
        ..WorldConfig::default()
    };
    let world = World::new(cfg, Mockup::cnc(1), q).expect("world");
    let ctl = ControllerConfig {
        lin_speed_mm_s: 10.0,
        ..ControllerConfig::default()
    };
    let mut robot = world.physical_robot(ctl, q).expect("robot");
    let mut physics = Physics::new(&world, &robot, PhysicsConfig::default()).expect("physics");
    let w_t_m = world.state().w_t_m;
    // Beside tower (1, 1) (x 0..10 mm in M), clear of it: a contact on the way would be a
    // contact stop, and the controller would refuse the push until acknowledged.
    let mut ptp = tip_at(w_t_m * Point3::new(-10.0, 5.0, 14.0));
    if let MotionCommand::Lin(t) = ptp {
        ptp = MotionCommand::Ptp(t);
    }
    robot.command(&ptp).expect("approach");
    let t0 = robot.motion_end_s();
    physics.drive(&mut robot, t0).expect("drive");
    assert!(physics.events().is_empty(), "{:?}", physics.events());
    robot
        .command(&tip_at(w_t_m * Point3::new(200.0, 5.0, 14.0)))
        .expect("push");
    (world, robot, physics)
}

fn bench(c: &mut Criterion) {
    // 20 s of pushing (2000 frames) per world; building one is not timed.
    c.bench_function(
        "rapier step per 10 ms tracker frame, robot pushing the mock-up",
        |b| {
            b.iter_custom(|iters| {
                let mut total = std::time::Duration::ZERO;
                let mut left = iters;
                while left > 0 {
                    let (_w, mut robot, mut physics) = pushing();
                    let n = left.min(2000);
                    let mut t = robot.now_s();
                    let start = std::time::Instant::now();
                    for _ in 0..n {
                        t += 0.01;
                        black_box(physics.drive(&mut robot, t).expect("drive"));
                    }
                    total += start.elapsed();
                    left -= n;
                }
                total
            })
        },
    );
    let (_w, mut robot, mut physics) = pushing();
    robot.stop().expect("stop");
    let mut t = robot.now_s();
    c.bench_function("rapier step per 10 ms tracker frame, all at rest", |b| {
        b.iter(|| {
            t += 0.01;
            black_box(physics.drive(&mut robot, t).expect("drive"))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
