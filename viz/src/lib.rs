//! navtwin-viz: Rerun logging of a navtwin run — tracker frames, cameras, geometry, the
//! robot, errors and events — so that a person can look at a run instead of reading it.
//!
//! Build a [`Viz`] from [`VizOptions`] (the `--rrd FILE`, `--viewer`, `--connect URL` and
//! `--viz-every N` flags); with none of the three sinks every log call returns at once
//! without allocating. The API takes navtwin-core types ([`navtwin_core::Pose`],
//! [`navtwin_core::TrackerFrame`], `nalgebra::Point3`) and plain numbers, so it does not depend
//! on the simulator. Open a recording with `rerun FILE.rrd` after
//! `pip install rerun-sdk==0.36.3` (the Python wheel matching the rerun crate 0.36).
//!
//! # Units and axes
//! One scene unit is **one millimetre**; poses, points and radii are logged in mm exactly as
//! navtwin computes them (converted to `f32`, i.e. ~0.1 µm resolution at 2 m). Rerun's
//! 3-D view is unit-free; the static note `notes/units` repeats this in the recording.
//! `world` is declared right-handed Z-up. A camera's frame C is x right, y down, z forward
//! (Rerun's default `RDF` for pinholes, OpenCV's convention).
//!
//! # Timelines
//! * `frame` — the tracker frame number (sequence);
//! * `sim_time` — the simulated (or tracker) time in seconds (duration).
//!
//! Both are set by [`Viz::set_time`] and, as in Rerun, they are **per thread**: log from the
//! thread that set the time. Rerun's implicit `log_tick`/`log_time` timelines are off.
//!
//! # Entity tree (stable: tests and users rely on these paths)
//! ```text
//! notes/units                              TextDocument: "1 unit = 1 mm" (static)
//! world                                    ViewCoordinates RIGHT_HAND_Z_UP (static); the scene
//!                                          frame: W (ground truth) in the sim, K in the lab
//! ├─ cameras/{camera}                      Transform3D world_T_C                  log_camera
//! │  ├─ image                              Pinhole: resolution, focal length,
//! │  │                                     principal point                        log_camera
//! │  │  └─ blobs                           Points2D, blob centroids (px)          log_camera_blobs *
//! │  └─ rays                               LineStrips3D in C, centre → marker     log_camera_rays *
//! ├─ truth/markers                         Points3D, ground-truth spheres         log_true_markers *
//! ├─ tracker                               Transform3D world_T_K                  log_tracker_placement
//! │  ├─ bodies/{body}                      Transform3D K_T_body + TransformAxes3D log_tracker_frame *
//! │  │  └─ markers                         Points3D in body coordinates, labelled
//! │  │                                     with the body name; green valid, red not
//! │  ├─ unlabelled                         Points3D in K                          log_tracker_frame *
//! │  ├─ pointer_calibration/poses          Points3D, origins of K_T_I             log_pointer_calibration
//! │  ├─ pointer_calibration/shafts         LineStrips3D, marker origin → fitted tip
//! │  ├─ pointer_calibration/pivot          Points3D, fitted pivot point in K
//! │  ├─ pointer_calibration/axis           LineStrips3D, fitted shaft axis
//! │  └─ registration_grid                  Points3D coloured by error             log_registration_grid
//! ├─ mockup                                Transform3D world_T_M                  log_mockup_pose
//! │  ├─ mesh                               Mesh3D in M (static)                   log_mockup_mesh
//! │  ├─ fiducials/registration             Points3D coloured by error (FRE set)   log_fiducial_errors
//! │  └─ fiducials/targets                  Points3D coloured by error (TRE set)   log_fiducial_errors
//! ├─ robot                                 Transform3D world_T_R                  log_robot_base
//! │  └─ links/{link}                       Transform3D R_T_link                   log_robot_links *
//! │     └─ visual_{k}                      Transform3D link_T_visual + Boxes3D,
//! │                                        Cylinders3D or Ellipsoids3D (static)   log_robot_shapes
//! └─ contacts                              Points3D + Arrows3D (normals), world   log_contacts *
//! series/{name}                            Scalars                                log_scalar
//! series/tracker/{body}/mean_error_mm      Scalars                                log_tracker_frame *
//! events/{kind}                            TextLog with a level                   log_event
//! ```
//! Calls marked `*` are per-frame state and obey the decimation (`--viz-every N`: only frames
//! whose number is a multiple of N are logged); the others (geometry, results, events) are
//! always logged. Names (`{camera}`, `{body}`, `{link}`) are single path parts: a `/` in a
//! name is kept inside the part, not split.

#![warn(missing_docs)]

mod calibration;
mod camera;
mod colormap;
mod convert;
mod error;
mod events;
mod mockup;
mod navigation;
mod options;
pub mod readback;
mod recorder;
mod robot;
mod tracker;

pub use calibration::{AXIS_HALF_LENGTH_MM, Line, PointerCalibrationView};
pub use camera::{CameraIntrinsics, IMAGE_PLANE_DISTANCE_MM};
pub use colormap::ErrorScale;
pub use error::{Result, VizError};
pub use events::{EventKind, EventLevel};
pub use mockup::{FIDUCIAL_RADIUS_MM, FiducialError, TriMesh};
pub use navigation::TOOL_AXIS_LENGTH_MM;
pub use options::VizOptions;
pub use recorder::{APPLICATION_ID, TIMELINE_FRAME, TIMELINE_SIM_TIME, Viz};
pub use robot::{CONTACT_NORMAL_LENGTH_MM, Contact, LinkVisual, Shape};
pub use tracker::{BODY_AXIS_LENGTH_MM, MARKER_RADIUS_MM};
