//! navtwin-model: the lab's real things as models, used alike by the simulator, the
//! navigation service, the Slicer scene and the studies. Three jobs, one main type each:
//!
//! - **the robot** — [`kr6::Kr6`], the KUKA KR6 R900 sixx from its bundled URDF (joint
//!   limits and speeds, forward kinematics of the flange and of every link, the link
//!   solids), and [`ik::Kr6Ik`], its closed-form inverse kinematics with KUKA's Status and
//!   Turn: every branch ([`ik::Kr6Ik::solve`]), the one the KRC4 drives to and so whether a
//!   pose is within reach ([`ik::Kr6Ik::choose`]), E6POS both ways;
//! - **the mock-up as designed** — [`mockup::NominalMockup`]: the fiducials of thesis
//!   Table 6.1, the solid blocks (axis-aligned boxes in M, mm) and the distance of a point
//!   from them, the mesh for the Slicer scene, the marker Mi and its mount — or, in its
//!   place, [`phantom::Phantom`]: a phantom of one's own, its fiducials as plain points
//!   (a Slicer markups file's, read by navtwin-devices) and the solid they bound;
//! - **the tools and their markers** — [`tools`]: the marker layouts, the pointer, the
//!   registration apparatus, the spin fixture and the navigation end-effector.
//!
//! Lengths in mm, angles in radians (degrees only in KUKA's A, B, C). No randomness and no
//! physics engine: the as-made mock-up, the robot's geometric errors and the contacts are
//! navtwin-sim's.
//!
//! ```
//! use navtwin_core::CartesianTarget;
//! use navtwin_model::ik::Kr6Ik;
//! use navtwin_model::kr6::Kr6;
//! use navtwin_model::mockup::NominalMockup;
//! use nalgebra::Point3;
//!
//! let kr6 = Kr6::load()?;
//! let ik = Kr6Ik::new(&kr6)?;
//! let home = [0.0, -90f64.to_radians(), 90f64.to_radians(), 0.0, 0.0, 0.0];
//! let target = CartesianTarget { r_t_f: kr6.fk(&home), status: None, turn: None };
//! let reached = ik.choose(&kr6, &target, &home)?;
//! assert!((kr6.fk(&reached.joints).translation() - target.r_t_f.translation()).norm() < 1e-6);
//!
//! let model = NominalMockup::cnc();
//! assert_eq!(model.fiducials.len(), 36);
//! // 72 mm above the 28 mm tower at ranks (4, 4), the nearest block.
//! assert_eq!(model.distance_mm(&Point3::new(59.0, 59.0, 100.0)), 72.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

pub mod ik;
pub mod kr6;
pub mod mockup;
pub mod phantom;
pub mod tools;
