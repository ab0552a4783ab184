//! Replay: the navigation service driven from a recording (`docs/recording.md`),
//! deterministically, through the replay devices of navtwin-devices' `replay` (the recorded
//! bytes decoded with the live links' decoders, in the order the live service consumed
//! them). The robot only collects the commands, so the commands (and the statuses) of a
//! replay are those of the live session. The service's clock is the recorded one
//! ([`ReplayClock`]): its time rules (a pose used too late, an expired verification) decide
//! on the recorded times, however fast or loaded the replaying machine; a recording without
//! clock records (format version 3) is replayed on the wall clock, as before.

use crate::error::{LiveError, Result};
use crate::kinematics::Kr6Reach;
use crate::service::{IssuedCommand, NavigationService, ServiceSettings, StepReport};
use navtwin_core::Clock;
use navtwin_devices::clock::SystemClock;
use navtwin_devices::record::Channel;
use navtwin_devices::replay::{Feed, ReplayClock, ReplayRobot, ReplaySlicer, ReplayTracker};

/// What a replay produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Replayed {
    /// The commands sent to the robot.
    pub commands: Vec<IssuedCommand>,
    /// Every step's report, up to the one that met the end of the recording (excluded).
    pub steps: Vec<StepReport>,
}

/// Replays a recording through a service with this calibration and these settings (those
/// of the live session), at the live tracker's frame rate.
pub fn replay(
    feed: Feed,
    calibration: navtwin_core::CalibrationSet,
    settings: ServiceSettings,
    rate_hz: f64,
) -> Result<Replayed> {
    let reach = Kr6Reach::load()?;
    let settings = ServiceSettings {
        reference_file: None,
        stylus_file: None,
        ..settings
    };
    let clock: Box<dyn Clock + Send> = if feed.holds(Channel::Clock) {
        Box::new(ReplayClock::new(feed.clone()))
    } else {
        tracing::warn!(
            "the recording has no clock readings (format 3): replayed on the wall clock"
        );
        Box::new(SystemClock::default())
    };
    let mut service = NavigationService::new(
        Box::new(ReplayTracker::new(feed.clone(), rate_hz)),
        Box::new(ReplayRobot::new(feed.clone())),
        Some(Box::new(ReplaySlicer::new(feed.clone()))),
        Box::new(reach),
        calibration,
        settings,
    )?
    .with_clock(clock);
    let mut steps = Vec::new();
    loop {
        // `navtwin live` stops the robot when the session ends (`Session::halt`), after its
        // last frame: once no tracker or Slicer record is left, what remains is that stop,
        // and the replay stops its robot too (each try consumes the replies of one).
        while feed.remaining() > 0
            && !feed.holds(Channel::NatNetData)
            && !feed.holds(Channel::OpenIgtLink)
        {
            let before = feed.remaining();
            if service.stop_robot().is_ok() || feed.remaining() == before {
                break;
            }
        }
        let report = service.step();
        if let Some(why) = feed.desync() {
            return Err(LiveError::Replay(why));
        }
        if report.ended && feed.remaining() == 0 {
            break;
        }
        steps.push(report);
    }
    Ok(Replayed {
        commands: service.commands().to_vec(),
        steps,
    })
}
