//! The thesis' procedures, written once against the bench ([`crate::bench::Optics`] and
//! [`crate::bench::Arm`]: the simulated lab or the live devices), one module each: the
//! pointer calibration ([`mod@pointer`]), the fiducial touches on the mock-up
//! ([`fiducials`]) and the robot-registration grid ([`robot_grid`]). The studies (navtwin-scenarios) and the live
//! world's start-up calibration ([`crate::world::SimLab::calibrate`]) call these, and
//! nothing else.

pub mod fiducials;
pub mod pointer;
pub mod robot_grid;
