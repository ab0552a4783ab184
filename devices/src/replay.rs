//! The replay reader: a recording (`docs/recording.md`, [`crate::record`]) read back as the
//! devices of the live session, deterministically. The recorded bytes are decoded with the
//! live links' decoders and in the order the live service consumed them: NatNet datagrams as [`NatNetTracker`] does
//! (ping responses set the protocol version, model definitions from the command socket
//! name the bodies, a frame flagged "models changed" takes the definitions fetched after
//! it), KukaVarProxy replies as [`KukaRobot`] reads them, OpenIGTLink messages as
//! [`IgtlSlicerLink`]'s poll delivers them; a recorded failure is returned by the call it
//! belongs to. The robot only collects the commands, so the commands (and the statuses) of
//! a replay are those of the live session. The recorded clock readings (version 4) are the
//! service's clock ([`ReplayClock`]), so that its time rules decide as they did live.
//!
//! [`NatNetTracker`]: crate::natnet::NatNetTracker
//! [`KukaRobot`]: crate::kukavarproxy::KukaRobot
//! [`IgtlSlicerLink`]: crate::openigtlink::IgtlSlicerLink

use crate::kukavarproxy::codec::decode_reply;
use crate::kukavarproxy::{E6Axis, E6Pos, KrlValue};
use crate::natnet::{
    MODELS_CHANGED, NatNetConfig, Packet, Version, body_names, decode_packet, to_tracker_frame,
};
use crate::openigtlink::received_slicer_message;
use crate::record::{
    Channel, ClockReading, Device, Failure, Header, Record, RecordError, RecordReader,
};
use nalgebra::Point3;
use navtwin_core::envelope::{ControllerSpeed, OperatingMode};
use navtwin_core::{
    Clock, DeviceError, MotionCommand, Pose, Robot, RobotState, SlicerLink, SlicerMessage, Tracker,
    TrackerFrame,
};
use std::collections::{HashMap, VecDeque};
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};

struct FeedState {
    /// The recording's header (`None` for a feed of records).
    header: Option<Header>,
    records: VecDeque<Record>,
    /// Offset of a last record cut short, dropped.
    cut_at: Option<u64>,
    /// Set when a record turned up where the live pipeline cannot have consumed it.
    desync: Option<String>,
}

/// The records not yet consumed, shared by the replay devices.
#[derive(Clone)]
pub struct Feed(Arc<Mutex<FeedState>>);

impl Feed {
    /// Reads a whole recording, refusing a damaged or corrupt one
    /// ([`RecordError::Damaged`] names the record); a last record cut short (a session
    /// killed while writing) is dropped, the records before it kept.
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        let mut records = VecDeque::new();
        let mut cut_at = None;
        let mut reader = RecordReader::open(path)?;
        let header = reader.header().clone();
        for r in &mut reader {
            match r {
                Ok(r) => records.push_back(r),
                Err(RecordError::Truncated { offset }) => cut_at = Some(offset),
                Err(e) => return Err(e),
            }
        }
        Ok(Self(Arc::new(Mutex::new(FeedState {
            header: Some(header),
            records,
            cut_at,
            desync: None,
        }))))
    }

    /// A feed of records.
    pub fn new(records: VecDeque<Record>) -> Self {
        Self(Arc::new(Mutex::new(FeedState {
            header: None,
            records,
            cut_at: None,
            desync: None,
        })))
    }

    /// The file offset of the last record if [`Feed::open`] dropped it as cut short.
    pub fn cut_at(&self) -> Option<u64> {
        self.lock().cut_at
    }

    /// The header of the recording [`Feed::open`] read (navtwin's version, the start, the
    /// digests of the configuration and calibration files); `None` for [`Feed::new`].
    pub fn header(&self) -> Option<Header> {
        self.lock().header.clone()
    }

    fn lock(&self) -> MutexGuard<'_, FeedState> {
        navtwin_core::sync::lock(&self.0)
    }

    /// Records not yet consumed.
    pub fn remaining(&self) -> usize {
        self.lock().records.len()
    }

    /// True when a record on `channel` is still to come.
    pub fn holds(&self, channel: Channel) -> bool {
        self.lock().records.iter().any(|r| r.channel == channel)
    }

    /// Takes the next record if it is on `channel`.
    fn take(&self, channel: Channel) -> Option<Record> {
        let mut s = self.lock();
        if s.records.front().is_some_and(|r| r.channel == channel) {
            s.records.pop_front()
        } else {
            None
        }
    }

    /// Takes the next records while they are on `channel`, at most `max`.
    fn take_run(&self, channel: Channel, max: usize) -> Vec<Record> {
        std::iter::from_fn(|| self.take(channel))
            .take(max)
            .collect()
    }

    /// Takes the next record if it is a failure of `device`, and returns its error.
    fn failure(&self, device: Device) -> Option<DeviceError> {
        let mut s = self.lock();
        let f = s
            .records
            .front()
            .filter(|r| r.channel == Channel::Failure)
            .and_then(|r| Failure::decode(&r.bytes))
            .filter(|f| f.device == device)?;
        s.records.pop_front();
        Some(f.error)
    }

    /// The error of a device that found the next record not its own (or the end).
    fn misplaced(&self, device: Device) -> DeviceError {
        self.out_of_place(&format!("{device:?} call"))
    }

    /// The error of a call (`what`) that found the next record not its own (or the end); a
    /// record there is a desynchronisation.
    fn out_of_place(&self, what: &str) -> DeviceError {
        let mut s = self.lock();
        let Some(r) = s.records.front() else {
            return DeviceError::disconnected("end of recording");
        };
        let why = format!(
            "{what} met a {:?} record (t = {} ns): the recording is not of this pipeline",
            r.channel, r.t_ns
        );
        s.desync.get_or_insert(why.clone());
        DeviceError::protocol(why)
    }

    /// Why the recording stopped matching what the pipeline consumed, if it did (a
    /// record where the live session cannot have read it).
    pub fn desync(&self) -> Option<String> {
        self.lock().desync.clone()
    }
}

/// The recorded tracker.
pub struct ReplayTracker {
    feed: Feed,
    version: Version,
    names: HashMap<i32, String>,
    camera_latency_ms: f64,
    rate_hz: f64,
}

impl ReplayTracker {
    /// The tracker of a recording at the live tracker's frame rate (NatNet 2.7 until a
    /// recorded ping response says otherwise; the V100:R2's latency, as the live client).
    pub fn new(feed: Feed, rate_hz: f64) -> Self {
        Self {
            feed,
            version: Version::V2_7,
            names: HashMap::new(),
            camera_latency_ms: NatNetConfig::default().camera_latency_ms,
            rate_hz,
        }
    }

    /// A datagram from Motive's command socket.
    fn command(&mut self, bytes: &[u8]) {
        match decode_packet(bytes, self.version) {
            Ok(Packet::PingResponse(s)) => self.version = s.natnet_version,
            Ok(Packet::ModelDef(m)) => self.names = body_names(&m),
            _ => {}
        }
    }
}

impl Tracker for ReplayTracker {
    fn next_frame(&mut self) -> std::result::Result<TrackerFrame, DeviceError> {
        loop {
            if let Some(e) = self.feed.failure(Device::Tracker) {
                return Err(e);
            }
            if let Some(r) = self.feed.take(Channel::NatNetCommand) {
                self.command(&r.bytes);
                continue;
            }
            let Some(r) = self.feed.take(Channel::NatNetData) else {
                return Err(self.feed.misplaced(Device::Tracker));
            };
            // Model definitions on the data socket do not rename the tracker's bodies
            // (live, only those it asked for do); other packets and rejects are skipped.
            if let Ok(Packet::FrameOfData(f)) = decode_packet(&r.bytes, self.version) {
                if f.params & MODELS_CHANGED != 0 {
                    while let Some(c) = self.feed.take(Channel::NatNetCommand) {
                        self.command(&c.bytes);
                    }
                }
                return Ok(to_tracker_frame(&f, &self.names, self.camera_latency_ms)?);
            }
        }
    }
    fn frame_rate_hz(&self) -> f64 {
        self.rate_hz
    }
}

/// The recorded clock: every reading is the one the live service made at that point of the
/// recording. A reading with no clock record next (a recording of another pipeline) is a
/// desynchronisation ([`Feed::desync`]) and repeats the last reading of its kind (0 before
/// the first); a recording without clock records (version 3) needs another clock.
pub struct ReplayClock {
    feed: Feed,
    last_monotonic_s: f64,
    last_unix_s: f64,
}

impl ReplayClock {
    /// The clock of a recording.
    pub fn new(feed: Feed) -> Self {
        Self {
            feed,
            last_monotonic_s: 0.0,
            last_unix_s: 0.0,
        }
    }

    /// The next record's reading if it is a clock record of this kind (taken), else a
    /// desynchronisation noted.
    fn read(&mut self, monotonic: bool) -> Option<f64> {
        let value = {
            let mut s = self.feed.lock();
            let value = s
                .records
                .front()
                .filter(|r| r.channel == Channel::Clock)
                .and_then(|r| ClockReading::decode(&r.bytes))
                .and_then(|reading| match reading {
                    ClockReading::Monotonic(v) if monotonic => Some(v),
                    ClockReading::Unix(v) if !monotonic => Some(v),
                    _ => None,
                });
            if value.is_some() {
                s.records.pop_front();
            }
            value
        };
        if value.is_none() {
            let what = if monotonic { "monotonic" } else { "Unix" };
            self.feed.out_of_place(&format!("{what} clock reading"));
        }
        value
    }
}

impl Clock for ReplayClock {
    fn monotonic_s(&mut self) -> f64 {
        if let Some(v) = self.read(true) {
            self.last_monotonic_s = v;
        }
        self.last_monotonic_s
    }
    fn unix_s(&mut self) -> f64 {
        if let Some(v) = self.read(false) {
            self.last_unix_s = v;
        }
        self.last_unix_s
    }
}

/// The recorded Slicer: delivers what the live poll delivered, swallows what is sent.
pub struct ReplaySlicer {
    feed: Feed,
}

impl ReplaySlicer {
    /// The Slicer link of a recording.
    pub fn new(feed: Feed) -> Self {
        Self { feed }
    }
}

impl SlicerLink for ReplaySlicer {
    fn send_transform(&mut self, _: &str, _: &Pose) -> std::result::Result<(), DeviceError> {
        Ok(())
    }
    fn send_points(&mut self, _: &str, _: &[Point3<f64>]) -> std::result::Result<(), DeviceError> {
        Ok(())
    }
    fn send_status(&mut self, _: &str, _: u16, _: &str) -> std::result::Result<(), DeviceError> {
        Ok(())
    }
    fn poll(&mut self) -> std::result::Result<Vec<SlicerMessage>, DeviceError> {
        let received = self.feed.take_run(Channel::OpenIgtLink, usize::MAX);
        if let Some(e) = self.feed.failure(Device::Slicer) {
            return Err(e);
        }
        Ok(received
            .iter()
            .filter_map(|r| received_slicer_message(&r.bytes))
            .collect())
    }
}

/// The recorded robot: reports the recorded states, accepts every command as the live
/// robot answered it.
pub struct ReplayRobot {
    feed: Feed,
}

/// `KukaRobot::state`'s reads, in its order: `$AXIS_ACT`, `$POS_ACT`, `COM_ACTION`.
const STATE_READS: usize = 3;

impl ReplayRobot {
    /// The robot of a recording: it only collects the commands.
    pub fn new(feed: Feed) -> Self {
        Self { feed }
    }

    /// The replies of one call (at most `max`), or the call's recorded failure.
    fn replies(&self, max: usize) -> std::result::Result<Vec<Record>, DeviceError> {
        let replies = self.feed.take_run(Channel::KukaVarProxy, max);
        match self.feed.failure(Device::Robot) {
            Some(e) => Err(e),
            None => Ok(replies),
        }
    }

    /// A call that succeeded live: its replies consumed.
    fn call(&self) -> std::result::Result<(), DeviceError> {
        self.replies(usize::MAX).map(|_| ())
    }
}

fn protocol(e: impl std::fmt::Display) -> DeviceError {
    DeviceError::protocol(e.to_string())
}

impl Robot for ReplayRobot {
    fn command(&mut self, _: &MotionCommand) -> std::result::Result<(), DeviceError> {
        self.call()
    }
    fn state(&mut self) -> std::result::Result<RobotState, DeviceError> {
        let replies = self.replies(STATE_READS)?;
        let values: Vec<String> = replies
            .iter()
            .map(|r| decode_reply(&r.bytes).map(|r| r.value).map_err(protocol))
            .collect::<std::result::Result<_, _>>()?;
        let [axis, pos, action] = values.as_slice() else {
            return Err(self.feed.misplaced(Device::Robot));
        };
        let r_t_f = E6Pos::parse_krl(pos)
            .and_then(|p| p.to_target())
            .map_err(protocol)?
            .r_t_f;
        Ok(RobotState {
            joints: E6Axis::parse_krl(axis).map_err(protocol)?.joints(),
            r_t_f,
            moving: i32::parse_krl(action).map_err(protocol)? != 0,
            time_s: 0.0,
        })
    }
    fn wait_idle(&mut self, _: f64) -> std::result::Result<RobotState, DeviceError> {
        self.state()
    }
    fn stop(&mut self) -> std::result::Result<(), DeviceError> {
        self.call()
    }
    /// `KukaRobot::controller_speed`'s two reads, in its order: `$MODE_OP`, `$OV_PRO`.
    fn controller_speed(&mut self) -> std::result::Result<ControllerSpeed, DeviceError> {
        let replies = self.replies(2)?;
        let values: Vec<String> = replies
            .iter()
            .map(|r| decode_reply(&r.bytes).map(|r| r.value).map_err(protocol))
            .collect::<std::result::Result<_, _>>()?;
        let [mode, percent] = values.as_slice() else {
            return Err(self.feed.misplaced(Device::Robot));
        };
        Ok(ControllerSpeed {
            mode: OperatingMode::parse_krl(mode).map_err(protocol)?,
            override_percent: f64::from(i32::parse_krl(percent).map_err(protocol)?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Recorder;
    use navtwin_core::DeviceErrorKind;

    #[test]
    fn a_cut_last_record_is_dropped_and_a_damaged_one_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.navtwrec");
        let header = Header::new("0.1.0", vec![]);
        let mut w = Recorder::create(&path, &header).unwrap();
        w.record_at(Channel::NatNetData, 1, &[1, 2, 3]).unwrap();
        w.record_at(Channel::OpenIgtLink, 2, &[4; 10]).unwrap();
        w.finish().unwrap();
        let whole = std::fs::read(&path).unwrap();
        // A third record cut inside its payload (a kill while writing).
        let mut cut = whole.clone();
        cut.extend_from_slice(&[1]);
        cut.extend_from_slice(&3u64.to_le_bytes());
        cut.extend_from_slice(&100u32.to_le_bytes());
        cut.extend_from_slice(&[0; 7]);
        std::fs::write(&path, &cut).unwrap();
        let feed = Feed::open(&path).unwrap();
        assert_eq!(feed.remaining(), 2);
        assert_eq!(feed.cut_at(), Some(whole.len() as u64));
        assert_eq!(feed.header(), Some(header));
        std::fs::write(&path, &whole).unwrap();
        assert_eq!(Feed::open(&path).unwrap().cut_at(), None);
        // A flipped byte in the second record's payload is damage, not a cut.
        let second = whole.len() - 4 - 10 - 13;
        let mut bad = whole;
        bad[second + 13 + 4] ^= 0x10;
        std::fs::write(&path, &bad).unwrap();
        assert_eq!(
            Feed::open(&path).err(),
            Some(RecordError::Damaged {
                index: 1,
                offset: second as u64
            })
        );
    }

    #[test]
    fn recorded_failures_are_returned_by_their_calls_and_strays_refused() {
        let fail = |device, error| Failure { device, error }.encode();
        let rec = |channel, bytes: Vec<u8>| Record {
            channel,
            t_ns: 0,
            bytes,
        };
        let timeout = DeviceError::timeout("no NatNet frame");
        let refused = DeviceError::refused("busy");
        let feed = Feed::new(VecDeque::from([
            rec(Channel::Failure, fail(Device::Tracker, timeout.clone())),
            rec(Channel::Failure, fail(Device::Robot, refused.clone())),
            rec(Channel::OpenIgtLink, vec![0; 3]),
        ]));
        let mut tracker = ReplayTracker {
            feed: feed.clone(),
            version: Version::V2_7,
            names: HashMap::new(),
            camera_latency_ms: 10.0,
            rate_hz: 100.0,
        };
        let mut robot = ReplayRobot { feed: feed.clone() };
        assert_eq!(tracker.next_frame().err(), Some(timeout));
        assert_eq!(robot.stop().err(), Some(refused));
        // An undecodable OpenIGTLink message is dropped, as the live link drops it.
        assert_eq!(ReplaySlicer { feed: feed.clone() }.poll(), Ok(vec![]));
        assert_eq!(
            tracker.next_frame().err(),
            Some(DeviceError::disconnected("end of recording"))
        );
        assert!(feed.desync().is_none());
        let feed = Feed::new(VecDeque::from([rec(Channel::KukaVarProxy, vec![])]));
        let mut tracker = ReplayTracker {
            feed: feed.clone(),
            ..tracker
        };
        assert!(matches!(
            tracker.next_frame(),
            Err(ref e) if e.kind() == DeviceErrorKind::Protocol
        ));
        assert!(feed.desync().is_some());
    }

    #[test]
    fn the_replay_clock_reads_the_recorded_readings_in_order_and_notes_a_stray() {
        let rec = |r: ClockReading| Record {
            channel: Channel::Clock,
            t_ns: 0,
            bytes: r.encode().to_vec(),
        };
        let feed = Feed::new(VecDeque::from([
            rec(ClockReading::Monotonic(1.5)),
            rec(ClockReading::Unix(1.8e9)),
            rec(ClockReading::Monotonic(1.6)),
        ]));
        let mut clock = ReplayClock::new(feed.clone());
        assert_eq!(clock.monotonic_s(), 1.5);
        assert_eq!(clock.unix_s(), 1.8e9);
        assert!(feed.desync().is_none());
        // The service reads the Unix clock where the live one read the monotonic clock: the
        // last Unix reading again, the record left, the desynchronisation noted.
        assert_eq!(clock.unix_s(), 1.8e9);
        assert_eq!(feed.remaining(), 1);
        assert!(feed.desync().is_some());
        assert_eq!(clock.monotonic_s(), 1.6);
        // At the end: the last reading, no further desynchronisation needed.
        assert_eq!(clock.monotonic_s(), 1.6);
    }
}
