//! Writes a recording to a temporary .rrd, decodes it with Rerun's own decoder and checks
//! the entity paths, row counts and a few values a viewer would show.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used)]

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use navtwin_core::{Pose, RigidBodyState, TrackerFrame};
use navtwin_viz::readback::{self, batches, has_data};
use navtwin_viz::{
    CameraIntrinsics, Contact, ErrorScale, EventKind, EventLevel, FiducialError, Line, LinkVisual,
    PointerCalibrationView, Shape, TriMesh, Viz, VizError, VizOptions,
};
use rerun::components::{Position2D, Position3D, Resolution, Scalar, Text, TextLogLevel};
use rerun::log::Chunk;
use std::path::Path;

/// All data chunks of the recording (not the blueprint) in an .rrd file.
fn read_chunks(path: &Path) -> Vec<Chunk> {
    readback::read_chunks(path).expect("a readable .rrd")
}

fn pose(t: [f64; 3], rpy: [f64; 3]) -> Pose {
    Pose::from(nalgebra::Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

fn body(name: &str, id: i32, k_t_b: Pose, valid: bool) -> RigidBodyState {
    let local = [
        [0.0, 0.0, 0.0],
        [50.0, 0.0, 0.0],
        [0.0, 70.0, 0.0],
        [20.0, 30.0, 40.0],
    ];
    RigidBodyState {
        id,
        name: name.to_owned(),
        pose: k_t_b,
        markers: local
            .iter()
            .map(|p| k_t_b.transform_point(&Point3::new(p[0], p[1], p[2])))
            .collect(),
        mean_error_mm: 0.1 * f64::from(id),
        tracking_valid: valid,
    }
}

fn tracker_frame(n: u64) -> TrackerFrame {
    let t = n as f64;
    TrackerFrame {
        frame_number: n,
        timestamp_s: t / 100.0,
        latency_ms: 10.0,
        rigid_bodies: vec![
            body(
                "Stylus",
                1,
                pose([100.0 + t, 20.0, 900.0], [0.1, 0.2, 0.3]),
                true,
            ),
            body(
                "Reference",
                2,
                pose([-50.0, 10.0, 1000.0], [0.0, 0.0, 0.5]),
                n.is_multiple_of(2),
            ),
        ],
        unlabelled: vec![Point3::new(1.0, 2.0 + t, 3.0)],
    }
}

const V100: CameraIntrinsics = CameraIntrinsics {
    width_px: 640,
    height_px: 480,
    fx_px: 750.0,
    fy_px: 750.0,
    cx_px: 320.5,
    cy_px: 239.5,
};

/// Logs a small run of `frames` tracker frames with everything navtwin-viz can log.
fn log_run(viz: &mut Viz, frames: u64) -> Result<(), VizError> {
    let cameras = [
        ("cam0", pose([0.0, -1500.0, 1200.0], [2.0, 0.0, 0.0])),
        ("cam1", pose([1200.0, -900.0, 1200.0], [2.0, 0.0, 0.8])),
        ("cam2", pose([-1200.0, -900.0, 1200.0], [2.0, 0.0, -0.8])),
    ];
    for (name, world_t_c) in &cameras {
        viz.log_camera(name, world_t_c, &V100)?;
    }
    let vertices = [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(100.0, 0.0, 0.0),
        Point3::new(100.0, 100.0, 0.0),
        Point3::new(0.0, 100.0, 0.0),
    ];
    viz.log_mockup_mesh(&TriMesh {
        vertices: &vertices,
        triangles: &[[0, 1, 2], [0, 2, 3]],
        normals: None,
    })?;
    viz.log_mockup_pose(&pose([0.0, 0.0, 800.0], [0.0, 0.0, 0.0]))?;
    let fiducials = [
        FiducialError {
            m_p: Point3::new(5.0, 5.0, 19.0),
            error_mm: 0.21,
            registered: true,
        },
        FiducialError {
            m_p: Point3::new(23.0, 5.0, 17.0),
            error_mm: 0.30,
            registered: false,
        },
        FiducialError {
            m_p: Point3::new(41.0, 5.0, 8.0),
            error_mm: 0.18,
            registered: true,
        },
    ];
    viz.log_fiducial_errors(&fiducials, &ErrorScale { max_mm: 0.5 })?;
    viz.log_robot_base(&pose([500.0, 0.0, 0.0], [0.0, 0.0, 0.0]))?;
    viz.log_robot_shapes(&[
        LinkVisual {
            link: "base_link",
            link_t_visual: Pose::identity(),
            shape: Shape::Cylinder {
                radius_mm: 100.0,
                length_mm: 200.0,
            },
            color: [255, 120, 0],
        },
        LinkVisual {
            link: "link_1",
            link_t_visual: pose([0.0, 0.0, 100.0], [0.0, 0.0, 0.0]),
            shape: Shape::Box {
                half_extents_mm: [80.0, 80.0, 100.0],
            },
            color: [255, 120, 0],
        },
        LinkVisual {
            link: "link_1",
            link_t_visual: Pose::identity(),
            shape: Shape::Sphere { radius_mm: 60.0 },
            color: [40, 40, 40],
        },
    ])?;
    for n in 0..frames {
        let frame = tracker_frame(n);
        viz.set_time(frame.frame_number, frame.timestamp_s);
        viz.log_tracker_frame(&frame)?;
        let markers: Vec<Point3<f64>> = frame
            .rigid_bodies
            .iter()
            .flat_map(|b| b.markers.iter().copied())
            .chain(frame.unlabelled.iter().copied())
            .collect();
        viz.log_true_markers(&markers)?;
        for (name, world_t_c) in &cameras {
            viz.log_camera_blobs(name, &[[100.0, 200.0 + n as f64], [300.0, 400.0]])?;
            viz.log_camera_rays(name, world_t_c, &markers)?;
        }
        viz.log_robot_links(&[
            ("base_link", Pose::identity()),
            (
                "link_1",
                pose([0.0, 0.0, 400.0], [0.0, 0.0, 0.01 * n as f64]),
            ),
        ])?;
        viz.log_contacts(&[Contact {
            world_p: Point3::new(10.0, 20.0, 830.0),
            world_n: Vector3::z(),
        }])?;
    }
    viz.log_pointer_calibration(&PointerCalibrationView {
        k_t_i: &[
            pose([0.0, 0.0, 900.0], [0.2, 0.0, 0.0]),
            pose([0.0, 0.0, 900.0], [-0.2, 0.0, 0.0]),
        ],
        i_p_tip: Some(Point3::new(0.0, 0.0, -120.0)),
        k_p_pivot: Some(Point3::new(0.0, 0.0, 780.0)),
        k_shaft_axis: Some(Line {
            point: Point3::new(0.0, 0.0, 840.0),
            direction: Vector3::z(),
        }),
    })?;
    viz.log_registration_grid(
        &[Point3::new(0.0, 0.0, 0.0), Point3::new(10.0, 0.0, 0.0)],
        &[0.3, 0.4],
        &ErrorScale { max_mm: 1.0 },
    )?;
    viz.log_scalar("verification/fre36_mm", 0.22)?;
    viz.log_event(
        EventKind::CalibrationRefused,
        EventLevel::Warn,
        "pivot: 3 poses < 10",
    )?;
    viz.log_event(
        EventKind::Breakaway,
        EventLevel::Error,
        "tool broke off at 12 N",
    )?;
    viz.flush()
}

#[test]
fn recording_holds_the_documented_entities_and_values() {
    // (The file also holds the default blueprint; read_chunks keeps the recording only.)
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rrd");
    let mut viz = Viz::new("roundtrip", &VizOptions::save(&path)).unwrap();
    assert!(viz.is_enabled());
    log_run(&mut viz, 10).unwrap();
    drop(viz);
    let chunks = read_chunks(&path);
    assert!(!chunks.is_empty(), "nothing was logged");

    let expected = [
        "notes/units",
        "world",
        "world/cameras/cam0",
        "world/cameras/cam0/image",
        "world/cameras/cam0/image/blobs",
        "world/cameras/cam0/rays",
        "world/cameras/cam2/rays",
        "world/truth/markers",
        "world/tracker/bodies/Stylus",
        "world/tracker/bodies/Stylus/markers",
        "world/tracker/bodies/Reference/markers",
        "world/tracker/unlabelled",
        "world/tracker/pointer_calibration/poses",
        "world/tracker/pointer_calibration/shafts",
        "world/tracker/pointer_calibration/pivot",
        "world/tracker/pointer_calibration/axis",
        "world/tracker/registration_grid",
        "world/mockup",
        "world/mockup/mesh",
        "world/mockup/fiducials/registration",
        "world/mockup/fiducials/targets",
        "world/robot",
        "world/robot/links/base_link",
        "world/robot/links/base_link/visual_0",
        "world/robot/links/link_1/visual_0",
        "world/robot/links/link_1/visual_1",
        "world/contacts",
        "series/verification/fre36_mm",
        "series/tracker/Stylus/mean_error_mm",
        "events/calibration_refused",
        "events/breakaway",
    ];
    for entity in expected {
        assert!(has_data(&chunks, entity), "no data at {entity}");
    }

    // A camera's resolution and focal length.
    let res: Vec<Vec<Resolution>> = batches(
        &chunks,
        "world/cameras/cam1/image",
        rerun::Pinhole::descriptor_resolution(),
    );
    assert_eq!(res.len(), 1);
    assert_eq!(res[0][0].0.x(), 640.0);
    assert_eq!(res[0][0].0.y(), 480.0);

    // A fiducial's position: the 3rd fiducial is the 2nd registered one, logged in M (mm).
    let reg: Vec<Vec<Position3D>> = batches(
        &chunks,
        "world/mockup/fiducials/registration",
        rerun::Points3D::descriptor_positions(),
    );
    assert_eq!(reg.len(), 1);
    assert_eq!(reg[0].len(), 2);
    assert_eq!(reg[0][1].0.0, [41.0, 5.0, 8.0]);
    let labels: Vec<Vec<Text>> = batches(
        &chunks,
        "world/mockup/fiducials/registration",
        rerun::Points3D::descriptor_labels(),
    );
    assert_eq!(labels[0][1].as_str(), "F2 0.180 mm");
    let targets: Vec<Vec<Position3D>> = batches(
        &chunks,
        "world/mockup/fiducials/targets",
        rerun::Points3D::descriptor_positions(),
    );
    assert_eq!(targets[0].len(), 1);

    // One row per frame for per-frame state, with the data of that frame.
    let unlabelled: Vec<Vec<Position3D>> = batches(
        &chunks,
        "world/tracker/unlabelled",
        rerun::Points3D::descriptor_positions(),
    );
    assert_eq!(unlabelled.len(), 10);
    let mut ys: Vec<f32> = unlabelled.iter().map(|b| b[0].0.0[1]).collect();
    ys.sort_by(f32::total_cmp);
    assert_eq!(ys, (0..10).map(|n| 2.0 + n as f32).collect::<Vec<_>>());
    let blobs: Vec<Vec<Position2D>> = batches(
        &chunks,
        "world/cameras/cam2/image/blobs",
        rerun::Points2D::descriptor_positions(),
    );
    assert_eq!(blobs.len(), 10);
    assert!(blobs.iter().all(|b| b.len() == 2));
    let rays: Vec<Vec<rerun::components::LineStrip3D>> = batches(
        &chunks,
        "world/cameras/cam0/rays",
        rerun::LineStrips3D::descriptor_strips(),
    );
    assert_eq!(rays.len(), 10);
    assert!(
        rays.iter().all(|b| b.len() == 9),
        "2 bodies × 4 + 1 unlabelled rays"
    );

    // Body markers are in body coordinates: the first is the body origin.
    let stylus: Vec<Vec<Position3D>> = batches(
        &chunks,
        "world/tracker/bodies/Stylus/markers",
        rerun::Points3D::descriptor_positions(),
    );
    assert_eq!(stylus.len(), 10);
    for b in &stylus {
        assert_eq!(b.len(), 4);
        let p = b[1].0.0;
        assert!(
            (p[0] - 50.0).abs() < 1e-3 && p[1].abs() < 1e-3 && p[2].abs() < 1e-3,
            "{p:?}"
        );
    }
    let errors: Vec<Vec<Scalar>> = batches(
        &chunks,
        "series/tracker/Reference/mean_error_mm",
        rerun::Scalars::descriptor_scalars(),
    );
    assert_eq!(errors.len(), 10);
    assert!(errors.iter().all(|b| (b[0].0.0 - 0.2).abs() < 1e-12));

    // Static geometry once; events with their levels.
    let mesh: Vec<Vec<Position3D>> = batches(
        &chunks,
        "world/mockup/mesh",
        rerun::Mesh3D::descriptor_vertex_positions(),
    );
    assert_eq!(mesh.len(), 1);
    assert_eq!(mesh[0].len(), 4);
    let level: Vec<Vec<TextLogLevel>> = batches(
        &chunks,
        "events/breakaway",
        rerun::TextLog::descriptor_level(),
    );
    assert_eq!(level[0][0].as_str(), TextLogLevel::ERROR);
}

#[test]
fn decimation_keeps_every_nth_frame_and_all_results() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("decimated.rrd");
    let options = VizOptions {
        every_nth_frame: 3,
        ..VizOptions::save(&path)
    };
    let mut viz = Viz::new("decimated", &options).unwrap();
    log_run(&mut viz, 10).unwrap();
    drop(viz);
    let chunks = read_chunks(&path);
    // Frames 0, 3, 6 and 9.
    let unlabelled: Vec<Vec<Position3D>> = batches(
        &chunks,
        "world/tracker/unlabelled",
        rerun::Points3D::descriptor_positions(),
    );
    assert_eq!(unlabelled.len(), 4);
    let links: Vec<Vec<rerun::components::Translation3D>> = batches(
        &chunks,
        "world/robot/links/link_1",
        rerun::Transform3D::descriptor_translation(),
    );
    assert_eq!(links.len(), 4);
    // Results logged after the loop are not decimated.
    let fre: Vec<Vec<Scalar>> = batches(
        &chunks,
        "series/verification/fre36_mm",
        rerun::Scalars::descriptor_scalars(),
    );
    assert_eq!(fre.len(), 1);
    assert_eq!(fre[0][0].0.0, 0.22);
}

#[test]
fn results_in_unsampled_frames_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unsampled.rrd");
    let options = VizOptions {
        every_nth_frame: 4,
        ..VizOptions::save(&path)
    };
    let mut viz = Viz::new("unsampled", &options).unwrap();
    assert!(!viz.set_time(5, 0.05));
    viz.log_tracker_frame(&tracker_frame(5)).unwrap();
    viz.log_event(
        EventKind::StaleTracking,
        EventLevel::Warn,
        "Reference not seen for 30 ms",
    )
    .unwrap();
    viz.log_scalar("tre_mm", 0.25).unwrap();
    drop(viz);
    let chunks = read_chunks(&path);
    assert!(
        !has_data(&chunks, "world/tracker/unlabelled"),
        "frame 5 is not a multiple of 4"
    );
    let text: Vec<Vec<Text>> = batches(
        &chunks,
        "events/stale_tracking",
        rerun::TextLog::descriptor_text(),
    );
    assert_eq!(text[0][0].as_str(), "Reference not seen for 30 ms");
    let tre: Vec<Vec<Scalar>> = batches(
        &chunks,
        "series/tre_mm",
        rerun::Scalars::descriptor_scalars(),
    );
    assert_eq!(tre.len(), 1);
}

#[test]
fn without_a_sink_nothing_is_recorded() {
    let mut viz = Viz::new("off", &VizOptions::default()).unwrap();
    assert!(!viz.is_enabled());
    assert!(!viz.set_time(0, 0.0));
    log_run(&mut viz, 3).unwrap();
}

#[test]
fn bad_options_are_typed_errors() {
    let zero = VizOptions {
        every_nth_frame: 0,
        ..VizOptions::default()
    };
    assert!(matches!(
        Viz::new("x", &zero),
        Err(VizError::ZeroDecimation)
    ));
    let url = VizOptions {
        connect: Some("http://127.0.0.1:9876".into()),
        ..VizOptions::default()
    };
    assert!(matches!(Viz::new("x", &url), Err(VizError::BadUrl { .. })));
    let dir = tempfile::tempdir().unwrap();
    let file = VizOptions::save(dir.path().join("no/such/dir/x.rrd"));
    assert!(matches!(
        Viz::new("x", &file),
        Err(VizError::File(_)) | Err(VizError::Stream(_))
    ));
}

#[test]
fn bad_geometry_is_a_typed_error() {
    let dir = tempfile::tempdir().unwrap();
    let viz = Viz::new("geometry", &VizOptions::save(dir.path().join("g.rrd"))).unwrap();
    let vertices = [Point3::origin(); 3];
    let mesh = TriMesh {
        vertices: &vertices,
        triangles: &[[0, 1, 3]],
        normals: None,
    };
    assert!(matches!(
        viz.log_mockup_mesh(&mesh),
        Err(VizError::MeshIndex {
            triangle: 0,
            index: 3,
            vertices: 3
        })
    ));
    assert!(matches!(
        viz.log_registration_grid(&[Point3::origin()], &[], &ErrorScale { max_mm: 1.0 }),
        Err(VizError::LengthMismatch { .. })
    ));
    let view = PointerCalibrationView {
        k_t_i: &[],
        i_p_tip: None,
        k_p_pivot: None,
        k_shaft_axis: Some(Line {
            point: Point3::origin(),
            direction: Vector3::zeros(),
        }),
    };
    assert!(matches!(
        viz.log_pointer_calibration(&view),
        Err(VizError::ZeroDirection)
    ));
}
