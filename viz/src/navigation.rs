//! The navigation of a live session or an emulated lab: the tool's target, the pose
//! commanded for it and the pose reached, as frames with axes under `world/navigation/`,
//! and the STATUS messages sent to Slicer as events.

use crate::convert::{path, transform};
use crate::error::Result;
use crate::recorder::Viz;
use navtwin_core::Pose;

/// Length of the axes drawn at a navigation pose (mm).
pub const TOOL_AXIS_LENGTH_MM: f32 = 30.0;

impl Viz {
    /// Logs `world_T_tool` with axes at `world/navigation/{name}` (`target`, `commanded`,
    /// `reached`) at the current time (never decimated: targets and commands are rare, the
    /// reached pose is sampled by its caller).
    pub fn log_tool_pose(&self, name: &str, world_t_tool: &Pose) -> Result<()> {
        let Some(rec) = self.stream() else {
            return Ok(());
        };
        let axes = rerun::TransformAxes3D::new(TOOL_AXIS_LENGTH_MM);
        rec.log(
            path(&["world", "navigation"], &[name]),
            &[&transform(world_t_tool) as &dyn rerun::AsComponents, &axes],
        )?;
        Ok(())
    }
}
