//! navtwin-nav: the navigation service of the thesis' ROS node (`slicer_surnav_node`, §8).
//!
//! Main type: [`service::NavigationService`] — each step reads the tracker, streams the
//! navigation transforms to Slicer, turns a Slicer `Target` (a pose in the model frame M)
//! into a robot command through the calibration chain, and holds the robot on any doubt
//! (stale tracking, a lost link, an unverified calibration). Around it:
//! [`session::Session::from_config`] builds it from a [`config::LiveConfig`] (navtwin-devices'
//! device sections plus calibration files and safety limits), its simulated devices, when
//! a section names `kind = "sim"`, from whoever links a simulator
//! ([`session::SimDevices`]: navtwin-lab's `live` module, wired by the CLI);
//! [`recording`] and [`replay`] record a session's wire bytes and drive the service from
//! them; [`observe`] lets a recording watch the service. This crate links no simulator:
//! the KR6's reach and the mock-up's geometry come from navtwin-model. See `docs/live.md`.

#![warn(missing_docs)]

pub mod config;
pub mod error;
pub mod kinematics;
pub mod motion_path;
pub mod observe;
pub mod recording;
pub mod replay;
pub mod service;
pub mod session;
pub mod slicer_scene;

pub use config::LiveConfig;
pub use error::LiveError;
pub use service::{NavigationService, ServiceSettings, StepReport};
