//! Events as Rerun text logs, and error time series as Rerun scalars.

use crate::error::Result;
use crate::recorder::Viz;
use rerun::{EntityPath, EntityPathPart};

/// What happened; each kind has its own entity `events/{kind}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EventKind {
    /// A pivot or spin calibration was refused (too few poses, residual out of band, …).
    CalibrationRefused,
    /// Two bodies touched (tool and mock-up, robot and table, …).
    Contact,
    /// The breakaway end effector broke off under excess force.
    Breakaway,
    /// A tracked body went stale (not seen, or its data too old).
    StaleTracking,
    /// A STATUS message the navigation service sent to Slicer.
    Status,
    /// Anything else worth a line in the log.
    Note,
}

impl EventKind {
    /// The entity name under `events/`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::CalibrationRefused => "calibration_refused",
            Self::Contact => "contact",
            Self::Breakaway => "breakaway",
            Self::StaleTracking => "stale_tracking",
            Self::Status => "status",
            Self::Note => "note",
        }
    }
}

/// Severity of an event (Rerun's text-log levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EventLevel {
    /// Detail.
    Debug,
    /// Normal operation.
    Info,
    /// Unexpected but handled.
    Warn,
    /// A failure of the run's purpose.
    Error,
}

impl EventLevel {
    fn rerun(self) -> rerun::TextLogLevel {
        rerun::TextLogLevel::from(match self {
            Self::Debug => rerun::TextLogLevel::DEBUG,
            Self::Info => rerun::TextLogLevel::INFO,
            Self::Warn => rerun::TextLogLevel::WARN,
            Self::Error => rerun::TextLogLevel::ERROR,
        })
    }
}

impl Viz {
    /// Logs an event at `events/{kind}` with its level and text, at the current time (never
    /// decimated).
    pub fn log_event(&self, kind: EventKind, level: EventLevel, text: &str) -> Result<()> {
        let Some(rec) = self.stream() else {
            return Ok(());
        };
        rec.log(
            EntityPath::new(vec![
                EntityPathPart::new("events"),
                EntityPathPart::new(kind.as_str()),
            ]),
            &rerun::TextLog::new(text).with_level(level.rerun()),
        )?;
        Ok(())
    }

    /// Logs one sample of the time series `name` at `series/{name}` (a `/` in `name` nests
    /// it, e.g. `verification/fre36_mm`), at the current time (never decimated).
    pub fn log_scalar(&self, name: &str, value: f64) -> Result<()> {
        let Some(rec) = self.stream() else {
            return Ok(());
        };
        let parts = std::iter::once("series")
            .chain(name.split('/').filter(|p| !p.is_empty()))
            .map(EntityPathPart::new)
            .collect();
        rec.log(EntityPath::new(parts), &rerun::Scalars::single(value))?;
        Ok(())
    }
}
