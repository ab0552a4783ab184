//! A navigation session on the simulated lab: the lab's world behind the service's
//! [`SimDevices`] (the tracker and robot in process on one clock, either alone beside a
//! device on its wire, both on loopback wires for a recording, the start-up calibration by
//! the lab's procedures), and [`LabSession`], the session of a live configuration with the
//! simulated world its `[sim]` section names.

use super::loopback::LoopbackSim;
use super::sections::LabSections;
use crate::world::{SharedSimRobot, SimLab, StartupReport, WallClockRobot};
use navtwin_core::sync::lock;
use navtwin_core::{CalibrationSet, Robot, Tracker};
use navtwin_devices::device_set::DeviceSections;
use navtwin_nav::LiveConfig;
use navtwin_nav::session::{Loopback, Session, SimDevices};
use std::path::Path;
use std::sync::Mutex;

/// The simulated lab as a session's simulated devices; it keeps what the session took from
/// it (the in-process robot, the start-up calibration's report).
pub struct LabDevices<'a> {
    lab: &'a SimLab,
    robot: Mutex<Option<SharedSimRobot>>,
    startup: Mutex<Option<StartupReport>>,
}

impl<'a> LabDevices<'a> {
    /// The devices of `lab`.
    pub fn new(lab: &'a SimLab) -> Self {
        Self {
            lab,
            robot: Mutex::new(None),
            startup: Mutex::new(None),
        }
    }

    /// The in-process robot handed to the session, when both devices are simulated.
    pub fn shared_robot(&self) -> Option<SharedSimRobot> {
        lock(&self.robot).clone()
    }

    /// What the start-up calibration measured, when the session ran it.
    pub fn startup(&self) -> Option<StartupReport> {
        lock(&self.startup).clone()
    }
}

impl SimDevices for LabDevices<'_> {
    fn calibrate(&self) -> navtwin_nav::error::Result<CalibrationSet> {
        let report = self.lab.calibrate()?;
        let calibration = report.calibration;
        *lock(&self.startup) = Some(report);
        Ok(calibration)
    }

    fn tracker_and_robot(
        &self,
    ) -> navtwin_nav::error::Result<(Box<dyn Tracker + Send>, Box<dyn Robot + Send>)> {
        let (t, r) = self.lab.devices()?;
        *lock(&self.robot) = Some(r.clone());
        Ok((Box::new(t), Box::new(r)))
    }

    fn tracker(&self) -> navtwin_nav::error::Result<Box<dyn Tracker + Send>> {
        Ok(Box::new(self.lab.tracker()?))
    }

    fn robot(&self) -> navtwin_nav::error::Result<Box<dyn Robot + Send>> {
        Ok(Box::new(WallClockRobot::new(self.lab.robot()?)))
    }

    fn on_loopback(&self, devices: &DeviceSections) -> navtwin_nav::error::Result<Loopback> {
        let (servers, devices, tracker_data) = LoopbackSim::start(devices, self.lab)?;
        Ok(Loopback {
            servers: Box::new(servers),
            devices,
            tracker_data,
        })
    }

    fn paced(&self) -> bool {
        self.lab.config().pace
    }
}

/// A session of a live configuration on the devices it names, the simulated ones from the
/// world of its `[sim]` section.
pub struct LabSession {
    /// The session.
    pub session: Session,
    /// The simulated lab, when a device is simulated.
    pub sim: Option<SimLab>,
    /// The in-process robot, when both tracker and robot are simulated (tests read its truth).
    pub sim_robot: Option<SharedSimRobot>,
    /// What the simulated start-up calibration measured.
    pub startup: Option<StartupReport>,
}

impl LabSession {
    /// [`Session::from_config_file`] with the simulated lab of `cfg`'s `[sim]` when a
    /// device is simulated.
    pub fn open(
        cfg: &LiveConfig,
        config_file: Option<&Path>,
        record: Option<&Path>,
    ) -> navtwin_nav::error::Result<Self> {
        let sections = LabSections::of(cfg)?;
        let sim = match &sections.sim {
            Some(s) if cfg.uses_sim() => Some(SimLab::new(s)?),
            _ => None,
        };
        let devices = sim.as_ref().map(LabDevices::new);
        let session = Session::from_config_file(
            cfg,
            config_file,
            record,
            devices.as_ref().map(|d| d as &dyn SimDevices),
        )?;
        let (sim_robot, startup) = devices
            .as_ref()
            .map_or((None, None), |d| (d.shared_robot(), d.startup()));
        Ok(Self {
            session,
            sim,
            sim_robot,
            startup,
        })
    }
}
