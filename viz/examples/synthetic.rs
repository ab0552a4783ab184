//! Writes a small synthetic recording (not a simulation: made-up motion) so that the entity
//! tree can be inspected without running a scenario:
//! `cargo run -p navtwin-viz --example synthetic -- /tmp/synthetic.rrd`, then `rerun /tmp/synthetic.rrd`.

// An example program: it says on stdout what it wrote.
#![allow(clippy::print_stdout)]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use navtwin_core::{Pose, RigidBodyState, TrackerFrame};
use navtwin_viz::{
    CameraIntrinsics, ErrorScale, EventKind, EventLevel, FiducialError, LinkVisual, Shape, TriMesh,
    Viz, VizOptions,
};

fn pose(t: [f64; 3], rpy: [f64; 3]) -> Pose {
    Pose::from(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

/// The 8 corners and 12 triangles of an axis-aligned box from the origin to `size`.
fn block(size: [f64; 3]) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let vertices = (0..8)
        .map(|i| {
            Point3::new(
                size[0] * f64::from(i & 1),
                size[1] * f64::from((i >> 1) & 1),
                size[2] * f64::from((i >> 2) & 1),
            )
        })
        .collect();
    let triangles = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    (vertices, triangles)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "synthetic.rrd".into());
    let mut viz = Viz::new("synthetic", &VizOptions::save(&path))?;
    let intrinsics = CameraIntrinsics {
        width_px: 640,
        height_px: 480,
        fx_px: 750.0,
        fy_px: 750.0,
        cx_px: 320.0,
        cy_px: 240.0,
    };
    let cameras: Vec<(String, Pose)> = (0..3)
        .map(|i| {
            let a = -0.6 + 0.6 * f64::from(i);
            (
                format!("cam{i}"),
                pose(
                    [1500.0 * a.sin(), -1500.0 * a.cos(), 1400.0],
                    [-2.3, 0.0, a],
                ),
            )
        })
        .collect();
    for (name, world_t_c) in &cameras {
        viz.log_camera(name, world_t_c, &intrinsics)?;
    }
    let (vertices, triangles) = block([100.0, 100.0, 40.0]);
    viz.log_mockup_mesh(&TriMesh {
        vertices: &vertices,
        triangles: &triangles,
        normals: None,
    })?;
    viz.log_mockup_pose(&pose([-50.0, -50.0, 700.0], [0.0, 0.0, 0.0]))?;
    let centres = [5.0, 23.0, 41.0, 59.0, 77.0, 95.0];
    let fiducials: Vec<FiducialError> = (0..36)
        .map(|k| FiducialError {
            m_p: Point3::new(centres[k % 6], centres[k / 6], 40.0 + (k % 7) as f64),
            error_mm: 0.1 + 0.3 * ((k * 7) % 36) as f64 / 36.0,
            registered: k % 2 == 0,
        })
        .collect();
    viz.log_fiducial_errors(&fiducials, &ErrorScale { max_mm: 0.5 })?;
    viz.log_robot_base(&pose([600.0, 0.0, 0.0], [0.0, 0.0, std::f64::consts::PI]))?;
    viz.log_robot_shapes(&[
        LinkVisual {
            link: "base",
            link_t_visual: pose([0.0, 0.0, 100.0], [0.0, 0.0, 0.0]),
            shape: Shape::Cylinder {
                radius_mm: 120.0,
                length_mm: 200.0,
            },
            color: [255, 120, 0],
        },
        LinkVisual {
            link: "arm",
            link_t_visual: pose([0.0, 0.0, 200.0], [0.0, 0.0, 0.0]),
            shape: Shape::Box {
                half_extents_mm: [50.0, 50.0, 200.0],
            },
            color: [255, 120, 0],
        },
        LinkVisual {
            link: "arm",
            link_t_visual: pose([0.0, 0.0, 420.0], [0.0, 0.0, 0.0]),
            shape: Shape::Sphere { radius_mm: 12.5 },
            color: [200, 200, 200],
        },
    ])?;
    for n in 0..300u64 {
        let t = n as f64 / 100.0;
        viz.set_time(n, t);
        let k_t_i = pose([30.0 * t.sin(), 20.0, 850.0], [0.3 * t.cos(), 0.2, t]);
        let local = [
            [0.0, 0.0, 0.0],
            [50.0, 0.0, 0.0],
            [0.0, 70.0, 0.0],
            [20.0, 30.0, 40.0],
        ];
        let markers: Vec<Point3<f64>> = local
            .iter()
            .map(|p| k_t_i.transform_point(&Point3::new(p[0], p[1], p[2])))
            .collect();
        let frame = TrackerFrame {
            frame_number: n,
            timestamp_s: t,
            latency_ms: 10.0,
            rigid_bodies: vec![RigidBodyState {
                id: 1,
                name: "Stylus".into(),
                pose: k_t_i,
                markers: markers.clone(),
                mean_error_mm: 0.1 + 0.02 * t.sin(),
                tracking_valid: n % 100 != 99,
            }],
            unlabelled: vec![Point3::new(0.0, 0.0, 740.0 + 5.0 * t)],
        };
        viz.log_tracker_frame(&frame)?;
        viz.log_true_markers(&markers)?;
        for (name, world_t_c) in &cameras {
            let c_t_w = world_t_c.inverse();
            let blobs: Vec<[f64; 2]> = markers
                .iter()
                .map(|p| {
                    let c = c_t_w.transform_point(p);
                    [750.0 * c.x / c.z + 320.0, 750.0 * c.y / c.z + 240.0]
                })
                .collect();
            viz.log_camera_blobs(name, &blobs)?;
            viz.log_camera_rays(name, world_t_c, &markers)?;
        }
        viz.log_robot_links(&[
            ("base", Pose::identity()),
            ("arm", pose([0.0, 0.0, 200.0], [0.4 * t.sin(), 0.0, 0.0])),
        ])?;
        viz.log_contacts(&[])?;
        if n % 100 == 99 {
            viz.log_event(
                EventKind::StaleTracking,
                EventLevel::Warn,
                "Stylus not valid",
            )?;
        }
        viz.log_scalar("tip_error_mm", 0.2 + 0.05 * (3.0 * t).sin())?;
    }
    viz.flush()?;
    println!("wrote {path}");
    Ok(())
}
