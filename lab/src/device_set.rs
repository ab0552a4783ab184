//! The one device set: which tracker, robot, Slicer link and operator a run uses, written the
//! same way in a scenario file and in a live configuration. The tracker, robot and Slicer
//! sections and their factory are navtwin-devices' ([`navtwin_devices::device_set`], each
//! wire kind's keys beside its driver); the operator is the lab's.
//!
//! ```toml
//! [tracker]
//! kind = "natnet"              # or "sim"
//! server = "192.168.1.10"      # Motive's address (its command socket)
//! local_address = "192.168.1.20"
//! [robot]
//! kind = "kukavarproxy"        # or "sim"
//! host = "192.168.1.30"
//! [slicer]
//! kind = "openigtlink"         # or "none"
//! bind = "127.0.0.1"
//! port = 18944
//! [operator]
//! kind = "timed"               # or "prompt"
//! dwell_s = 3.0
//! ```
//!
//! Every section may be left out: the simulated tracker and robot, no Slicer, a prompting
//! operator. Unknown keys are refused with their name.

use crate::error::{LabError, Result};
use navtwin_devices::device_set::take_sections;
pub use navtwin_devices::device_set::{
    DeviceSections, KvpSection, NatNetSection, RobotConfig, SlicerConfig, TrackerConfig,
};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The keys of a configuration table that belong to the device set.
pub const SECTIONS: [&str; 4] = ["tracker", "robot", "slicer", "operator"];

/// `[operator]`: who does the hand-held steps of a procedure on live devices.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum OperatorConfig {
    /// A person: each step is shown and waits for Enter.
    #[default]
    Prompt,
    /// Non-interactive: each step is shown and given `dwell_s` seconds.
    Timed {
        /// Seconds per step.
        dwell_s: f64,
    },
    /// A person at the terminal, no Enter needed for hand-held steps: each step is shown
    /// and recording starts once the tool is tracked and held still ([`crate::operator::Dwell`]);
    /// a step on the robot (mounting the apparatus) still waits for Enter.
    Dwell(crate::operator::Dwell),
    /// The stand-in operator of an emulated lab (`navtwin emulate lab`), reached at
    /// `stand_in` ([`crate::stand_in`]): it acts each step in front of the emulated cameras.
    Scripted {
        /// The stand-in's address (`navtwin emulate lab --operator`, default 127.0.0.1:7001).
        stand_in: std::net::SocketAddr,
    },
}

/// The device set of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct DeviceSet {
    /// The tracker.
    #[serde(default)]
    pub tracker: TrackerConfig,
    /// The robot.
    #[serde(default)]
    pub robot: RobotConfig,
    /// The Slicer link.
    #[serde(default)]
    pub slicer: SlicerConfig,
    /// Who does the hand-held steps with a live tracker.
    #[serde(default)]
    pub operator: OperatorConfig,
}

impl DeviceSet {
    /// Takes the device sections ([`SECTIONS`]) out of a configuration table read from
    /// `path` and checks them; the rest of the table is left to its own schema.
    pub fn take_from(table: &mut toml::Table, path: &Path) -> Result<Self> {
        let set: Self = take_sections(table, &SECTIONS, path)?;
        set.validate()?;
        Ok(set)
    }

    /// The set of `devices` with `operator`.
    pub fn new(devices: DeviceSections, operator: OperatorConfig) -> Self {
        Self {
            tracker: devices.tracker,
            robot: devices.robot,
            slicer: devices.slicer,
            operator,
        }
    }

    /// The tracker, robot and Slicer sections.
    pub fn sections(&self) -> DeviceSections {
        DeviceSections {
            tracker: self.tracker.clone(),
            robot: self.robot.clone(),
            slicer: self.slicer.clone(),
        }
    }

    /// The sections as a table (the inverse of [`DeviceSet::take_from`]).
    pub fn to_table(&self) -> Result<toml::Table> {
        toml::Table::try_from(self).map_err(|e| LabError::invalid("devices", e.to_string()))
    }

    /// True when the tracker is live.
    pub fn tracker_is_live(&self) -> bool {
        !matches!(self.tracker, TrackerConfig::Sim)
    }

    /// True when the tracker or the robot is simulated.
    pub fn uses_sim(&self) -> bool {
        matches!(self.tracker, TrackerConfig::Sim) || matches!(self.robot, RobotConfig::Sim)
    }

    /// True when both the tracker and the robot are simulated.
    pub fn all_sim(&self) -> bool {
        matches!(self.tracker, TrackerConfig::Sim) && matches!(self.robot, RobotConfig::Sim)
    }

    /// Refuses values no device can work with.
    pub fn validate(&self) -> Result<()> {
        self.sections().validate()?;
        if let OperatorConfig::Dwell(d) = &self.operator {
            d.validate()?;
        }
        if let OperatorConfig::Timed { dwell_s } = self.operator {
            navtwin_core::finite::non_negative("operator.dwell_s", dwell_s)?;
        }
        Ok(())
    }

    /// Refuses a live robot seen by the simulated tracker (the sim's cameras cannot see a
    /// real arm).
    pub fn refuse_live_robot_with_sim_tracker(&self) -> Result<()> {
        if !self.tracker_is_live() && !matches!(self.robot, RobotConfig::Sim) {
            return Err(LabError::LiveDeviceUnavailable {
                device: "robot",
                kind: self.robot.kind(),
            });
        }
        Ok(())
    }

    /// Refuses any live device (studies that run on the simulated lab only).
    pub fn require_sim(&self) -> Result<()> {
        if self.tracker_is_live() {
            return Err(LabError::LiveDeviceUnavailable {
                device: "tracker",
                kind: self.tracker.kind(),
            });
        }
        self.refuse_live_robot_with_sim_tracker()?;
        self.refuse_slicer()
    }

    /// Refuses a Slicer link (no study uses one).
    pub fn refuse_slicer(&self) -> Result<()> {
        match self.slicer {
            SlicerConfig::Openigtlink { .. } => Err(LabError::LiveDeviceUnavailable {
                device: "slicer",
                kind: "openigtlink",
            }),
            SlicerConfig::None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<(DeviceSet, toml::Table)> {
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| LabError::invalid("test", e.to_string()))?;
        let set = DeviceSet::take_from(&mut table, Path::new("test.toml"))?;
        Ok((set, table))
    }

    #[test]
    fn absent_sections_are_the_simulated_lab_and_other_keys_stay() {
        let (set, rest) = parse("name = \"x\"\n[study]\nkind = \"k\"\n").unwrap();
        assert_eq!(set, DeviceSet::default());
        assert!(set.all_sim());
        assert!(rest.contains_key("name") && rest.contains_key("study"));
    }

    #[test]
    fn live_sections_parse_beside_the_operator() {
        let (set, rest) = parse(
            "[tracker]\nkind = \"natnet\"\nserver = \"10.0.0.1\"\nlocal_address = \"10.0.0.2\"\n\
             [robot]\nkind = \"kukavarproxy\"\nhost = \"10.0.0.3\"\n\
             [operator]\nkind = \"timed\"\ndwell_s = 2.5\n",
        )
        .unwrap();
        assert!(rest.is_empty());
        assert_eq!(
            (set.tracker.kind(), set.robot.kind()),
            ("natnet", "kukavarproxy")
        );
        assert_eq!(set.operator, OperatorConfig::Timed { dwell_s: 2.5 });
        assert!(set.tracker_is_live() && !set.uses_sim());
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused_by_name() {
        let e = parse("[tracker]\nkind = \"sim\"\nsever = \"1.2.3.4\"\n").unwrap_err();
        assert!(e.to_string().contains("sever"), "{e}");
        let e = parse(
            "[tracker]\nkind = \"natnet\"\nserver = \"10.0.0.1\"\nlocal_address = \"10.0.0.2\"\n\
             multicast = \"10.0.0.9\"\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("tracker.multicast"), "{e}");
        let e = parse("[operator]\nkind = \"timed\"\ndwell_s = -1.0\n").unwrap_err();
        assert!(e.to_string().contains("operator.dwell_s"), "{e}");
        let e = parse("[operator]\nkind = \"dwell\"\nstil_mm = 1.0\n").unwrap_err();
        assert!(e.to_string().contains("stil_mm"), "{e}");
        let e = parse("[operator]\nkind = \"dwell\"\nstill_mm = 0.0\n").unwrap_err();
        assert!(e.to_string().contains("still_mm"), "{e}");
    }

    #[test]
    fn a_dwelling_operator_takes_its_rule_or_the_defaults() {
        let (set, _) = parse("[operator]\nkind = \"dwell\"\n").unwrap();
        assert_eq!(
            set.operator,
            OperatorConfig::Dwell(crate::operator::Dwell::default())
        );
        let (set, _) =
            parse("[operator]\nkind = \"dwell\"\nstill_mm = 0.5\ndwell_s = 2.0\n").unwrap();
        let OperatorConfig::Dwell(d) = set.operator else {
            panic!("{:?}", set.operator)
        };
        assert_eq!((d.still_mm, d.dwell_s, d.timeout_s), (0.5, 2.0, 120.0));
        let (set, _) =
            parse("[operator]\nkind = \"scripted\"\nstand_in = \"127.0.0.1:7001\"\n").unwrap();
        assert!(matches!(set.operator, OperatorConfig::Scripted { .. }));
    }

    #[test]
    fn a_live_robot_needs_a_live_tracker_and_studies_refuse_slicer() {
        let (set, _) = parse("[robot]\nkind = \"kukavarproxy\"\nhost = \"h\"\n").unwrap();
        assert!(set.refuse_live_robot_with_sim_tracker().is_err());
        let (set, _) =
            parse("[slicer]\nkind = \"openigtlink\"\nbind = \"127.0.0.1\"\nport = 0\n").unwrap();
        assert!(set.refuse_slicer().is_err() && set.require_sim().is_err());
    }

    #[test]
    fn a_device_set_round_trips_through_its_table() {
        let (set, _) = parse("[operator]\nkind = \"timed\"\ndwell_s = 1.0\n").unwrap();
        let mut table = set.to_table().unwrap();
        assert_eq!(
            DeviceSet::take_from(&mut table, Path::new("t")).unwrap(),
            set
        );
    }
}
