//! Where things stand in the lab's world frame W (the cameras converge on the W origin):
//! the mock-up in its two mounts, and the station where the pointer is defined, pivoted and
//! spun. Chosen, documented, and the same for every study and for the live world.

use crate::scenes::touching;
use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::Pose;
use serde::{Deserialize, Serialize};

/// How the mock-up is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mount {
    /// Fixed in the room: fiducials measured in K.
    Fixed,
    /// Tracked by its marker Mi: fiducials measured in Mi.
    Mobile,
}

/// `W_T_M`: fixed, the block centred under the cameras' target; mobile, moved 20 mm along
/// y and turned −10° about the vertical (the marker Mi travels with it). The mobile pose is
/// one where no two of Mi's spheres merge in any camera's image: the sim's Mi is nearly
/// planar and many orientations (e.g. ±20–30°) lose a sphere to blob merging, as a real
/// tracker would.
pub fn w_t_m(mount: Mount) -> Pose {
    let centre = Pose::from_translation(Vector3::new(-50.0, -50.0, -15.0));
    match mount {
        Mount::Fixed => centre,
        Mount::Mobile => {
            Pose::from_parts(
                Rotation3::from_axis_angle(&Vector3::z_axis(), -10f64.to_radians()),
                Vector3::new(0.0, 20.0, 0.0),
            ) * centre
        }
    }
}

/// `W_T_U` where the pointer is defined, pivoted and spun: the tip at the W origin, the
/// shaft leaning 20° away from the cameras, the marker facing them (+x).
pub fn pointer_station() -> Pose {
    let lean = Rotation3::from_axis_angle(&Vector3::y_axis(), -20f64.to_radians());
    touching(Point3::origin(), lean * Vector3::z(), Vector3::x())
}
