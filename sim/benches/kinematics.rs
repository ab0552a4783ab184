//! KR6 R900 sixx kinematics timing: forward kinematics of the flange, of all links, and
//! the analytic inverse (all branches and ±360° copies, limit-filtered), and the world's
//! contact query at one set-point next to the mock-up.

// A bench: its setup unwraps (clippy.toml covers #[test] only).
#![allow(clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use navtwin_model::ik::Kr6Ik;
use navtwin_model::kr6::Kr6;
use navtwin_model::tools::{FlangeTool, NavigationTip};
use navtwin_sim::mockup::Mockup;
use navtwin_sim::world::{World, WorldConfig};
use std::hint::black_box;

fn kinematics(c: &mut Criterion) {
    let kr6 = Kr6::load().expect("bundled URDF");
    let ik = Kr6Ik::new(&kr6).expect("OPW chain");
    let q = [0.3, -1.2, 1.4, 0.4, 0.7, -0.5];
    let target = kr6.fk(&q);
    c.bench_function("fk_flange", |b| b.iter(|| kr6.fk(black_box(&q))));
    c.bench_function("fk_all_links", |b| b.iter(|| kr6.link_poses(black_box(&q))));
    c.bench_function("ik_all_branches", |b| {
        b.iter(|| ik.solve(black_box(&target), &q).map(|s| s.len()))
    });
    // Navigation point 1 mm above a tower top: near misses to test, no contact.
    let tool = NavigationTip::default();
    let cfg = WorldConfig {
        tool: FlangeTool::Navigation(tool),
        ..WorldConfig::default()
    };
    let world = World::new(cfg, Mockup::cnc(1), q).expect("world");
    let fid = world.fiducials_w()[21];
    let down =
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), std::f64::consts::PI);
    let r_t_f = navtwin_core::Pose::from_parts(
        down,
        fid.coords + nalgebra::Vector3::new(0.0, 0.0, tool.length_mm + 1.0),
    );
    let near = ik.solve(&r_t_f, &q).expect("reachable")[0].joints;
    c.bench_function("contact_query_near_mockup", |b| {
        b.iter(|| world.contact_at(black_box(&near)).is_some())
    });
}

criterion_group!(benches, kinematics);
criterion_main!(benches);
