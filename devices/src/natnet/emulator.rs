//! A Motive 1.7.2 stand-in: streams any [`Tracker`] as NatNet 2.7 frames at its frame
//! rate (multicast or unicast) and answers ping and model-definition requests on the
//! command port, as Motive does.

use super::codec::{
    DataDescription, ModelDefs, Packet, RigidBodyDescription, Sender, decode_packet, encode_packet,
    encode_packet_into,
};
use super::error::NatNetError;
use super::mapping::from_tracker_frame;
use super::protocol::{COMMAND_PORT, DATA_PORT, MULTICAST_GROUP, Version};
use super::send_log::{SendLog, Stamp};
use navtwin_core::{DeviceErrorKind, Tracker};
use socket2::{Domain, Protocol, Socket, Type};
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the emulator's threads look at the stop flag.
const POLL: Duration = Duration::from_millis(20);

/// Where the emulator listens and where it sends.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Local interface: command socket, data source, multicast interface.
    pub local_address: Ipv4Addr,
    /// Command port (1510; 0 picks a free one).
    pub command_port: u16,
    /// Where frames go: a multicast group (sent on `local_address`) or a unicast address.
    pub destination: SocketAddrV4,
    /// Marker size reported for every marker (m).
    pub marker_size_m: f32,
    /// Where to log each datagram's frame number and send time ([`super::send_log`]);
    /// none by default.
    pub send_log: Option<PathBuf>,
}

impl Default for EmulatorConfig {
    /// Motive's defaults on the loopback interface: multicast 239.255.42.99:1511, command
    /// port 1510, the lab's 24 mm spheres (as in the Motive 1.7.2 captures).
    fn default() -> Self {
        Self {
            local_address: Ipv4Addr::LOCALHOST,
            command_port: COMMAND_PORT,
            destination: SocketAddrV4::new(MULTICAST_GROUP, DATA_PORT),
            marker_size_m: 0.024,
            send_log: None,
        }
    }
}

fn parse_v4(s: &str, default_port: u16) -> Result<SocketAddrV4, NatNetError> {
    s.parse::<SocketAddrV4>()
        .or_else(|_| {
            s.parse::<Ipv4Addr>()
                .map(|ip| SocketAddrV4::new(ip, default_port))
        })
        .map_err(|_| NatNetError::Config(format!("{s:?} is not an IPv4 address[:port]")))
}

impl EmulatorConfig {
    /// The configuration of `navtwin emulate motive [--local-address ADDR] [--multicast
    /// GROUP | --unicast ADDR]`: addresses as `ip` or `ip:port` (data port 1511 by default).
    pub fn from_cli(
        local_address: Option<&str>,
        multicast: Option<&str>,
        unicast: Option<&str>,
    ) -> Result<Self, NatNetError> {
        let mut c = Self::default();
        if let Some(a) = local_address {
            c.local_address = a
                .parse()
                .map_err(|_| NatNetError::Config(format!("{a:?} is not an IPv4 address")))?;
        }
        c.destination = match (multicast, unicast) {
            (Some(_), Some(_)) => {
                return Err(NatNetError::Config(
                    "--multicast and --unicast exclude each other".into(),
                ));
            }
            (Some(g), None) => {
                let d = parse_v4(g, DATA_PORT)?;
                if !d.ip().is_multicast() {
                    return Err(NatNetError::Config(format!("{g} is not a multicast group")));
                }
                d
            }
            (None, Some(u)) => parse_v4(u, DATA_PORT)?,
            (None, None) => c.destination,
        };
        Ok(c)
    }
}

/// A running emulator; stops (and joins its threads) on [`MotiveEmulator::stop`] or drop.
#[derive(Debug)]
pub struct MotiveEmulator {
    stop: Arc<AtomicBool>,
    frames_sent: Arc<AtomicU64>,
    command_address: SocketAddr,
    threads: Vec<JoinHandle<()>>,
}

/// What Motive 1.7.2 answers a ping with.
fn motive_sender() -> Sender {
    Sender {
        app_name: "NatNetLib".into(),
        app_version: Version::V2_7,
        natnet_version: Version::V2_7,
    }
}

fn data_socket(config: &EmulatorConfig) -> Result<UdpSocket, NatNetError> {
    let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    socket.bind(&SocketAddrV4::new(config.local_address, 0).into())?;
    if config.destination.ip().is_multicast() {
        socket.set_multicast_if_v4(&config.local_address)?;
        socket.set_multicast_loop_v4(true)?;
        socket.set_multicast_ttl_v4(1)?;
    }
    Ok(socket.into())
}

impl MotiveEmulator {
    /// Binds the sockets and starts streaming `tracker` with these rigid-body definitions
    /// (the model definitions it answers with).
    pub fn start(
        tracker: Box<dyn Tracker + Send>,
        bodies: Vec<RigidBodyDescription>,
        config: EmulatorConfig,
    ) -> Result<Self, NatNetError> {
        let command =
            UdpSocket::bind(SocketAddrV4::new(config.local_address, config.command_port))?;
        Self::start_on(tracker, bodies, config, command)
    }

    /// [`Self::start`] answering commands on `command`, a socket bound already (its
    /// address, not `config.command_port`, is where clients ping): a test's socket whose
    /// port a client was told before the emulator started.
    pub fn start_on(
        tracker: Box<dyn Tracker + Send>,
        bodies: Vec<RigidBodyDescription>,
        config: EmulatorConfig,
        command: UdpSocket,
    ) -> Result<Self, NatNetError> {
        let rate = tracker.frame_rate_hz();
        if !navtwin_core::finite::is_positive(rate) {
            return Err(NatNetError::Config(format!("tracker frame rate {rate} Hz")));
        }
        let model = ModelDefs {
            datasets: bodies.into_iter().map(DataDescription::RigidBody).collect(),
        };
        command.set_read_timeout(Some(POLL))?;
        let command_address = command.local_addr()?;
        let data = data_socket(&config)?;
        let log = config
            .send_log
            .as_deref()
            .map(SendLog::create)
            .transpose()?;
        let stop = Arc::new(AtomicBool::new(false));
        let frames_sent = Arc::new(AtomicU64::new(0));
        let latest = Arc::new(Mutex::new(Vec::new()));
        let responder = {
            let (stop, latest) = (stop.clone(), latest.clone());
            std::thread::spawn(move || answer_commands(&command, &model, &latest, &stop))
        };
        let streamer = {
            let (stop, sent) = (stop.clone(), frames_sent.clone());
            std::thread::spawn(move || {
                stream(tracker, &data, &config, log, &latest, &sent, &stop);
            })
        };
        Ok(Self {
            stop,
            frames_sent,
            command_address,
            threads: vec![responder, streamer],
        })
    }

    /// The command socket's address (ping and model definitions go here).
    pub fn command_address(&self) -> SocketAddr {
        self.command_address
    }

    /// Frames sent so far.
    pub fn frames_sent(&self) -> u64 {
        self.frames_sent.load(Ordering::Relaxed)
    }

    /// True while frames are streaming (false after the tracker disconnected).
    pub fn is_streaming(&self) -> bool {
        self.threads.get(1).is_some_and(|t| !t.is_finished())
    }

    /// Stops streaming and answering; returns the number of frames sent.
    pub fn stop(mut self) -> u64 {
        self.shutdown();
        self.frames_sent()
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            if t.join().is_err() {
                tracing::error!("Motive emulator thread panicked");
            }
        }
    }
}

impl Drop for MotiveEmulator {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Runs an emulator until `stop` is set or the tracker disconnects (what the CLI's
/// `navtwin emulate motive` calls); returns the number of frames sent.
pub fn run_motive_emulator(
    tracker: Box<dyn Tracker + Send>,
    bodies: Vec<RigidBodyDescription>,
    config: EmulatorConfig,
    stop: &AtomicBool,
) -> Result<u64, NatNetError> {
    let emulator = MotiveEmulator::start(tracker, bodies, config)?;
    tracing::info!(
        "Motive emulator: commands on {}",
        emulator.command_address()
    );
    while !stop.load(Ordering::Relaxed) && emulator.is_streaming() {
        std::thread::sleep(POLL);
    }
    Ok(emulator.stop())
}

fn answer_commands(
    command: &UdpSocket,
    model: &ModelDefs,
    latest: &Mutex<Vec<u8>>,
    stop: &AtomicBool,
) {
    let mut buf = vec![0u8; 65_536];
    while !stop.load(Ordering::Relaxed) {
        let Ok((n, from)) = command.recv_from(&mut buf) else {
            continue;
        };
        let reply = match decode_packet(&buf[..n], Version::V2_7) {
            Ok(Packet::Ping(_)) => {
                encode_packet(&Packet::PingResponse(motive_sender()), Version::V2_7)
            }
            Ok(Packet::RequestModelDef) => {
                encode_packet(&Packet::ModelDef(model.clone()), Version::V2_7)
            }
            Ok(Packet::RequestFrameOfData) => match latest.lock() {
                Ok(frame) if !frame.is_empty() => Ok(frame.clone()),
                _ => encode_packet(&Packet::UnrecognizedRequest, Version::V2_7),
            },
            Ok(other) => {
                tracing::debug!("Motive emulator: unrecognised request {other:?} from {from}");
                encode_packet(&Packet::UnrecognizedRequest, Version::V2_7)
            }
            Err(e) => {
                tracing::warn!("Motive emulator: rejected command from {from}: {e}");
                continue;
            }
        };
        match reply {
            Ok(bytes) => {
                if let Err(e) = command.send_to(&bytes, from) {
                    tracing::warn!("Motive emulator: reply to {from} failed: {e}");
                }
            }
            Err(e) => tracing::error!("Motive emulator: cannot encode reply: {e}"),
        }
    }
}

fn stream(
    mut tracker: Box<dyn Tracker + Send>,
    data: &UdpSocket,
    config: &EmulatorConfig,
    mut log: Option<SendLog>,
    latest: &Mutex<Vec<u8>>,
    sent: &AtomicU64,
    stop: &AtomicBool,
) {
    let period = Duration::from_secs_f64(1.0 / tracker.frame_rate_hz());
    let mut next = Instant::now();
    let mut bytes = Vec::with_capacity(1024);
    while !stop.load(Ordering::Relaxed) {
        match tracker.next_frame() {
            Ok(frame) => {
                let packet = Packet::FrameOfData(from_tracker_frame(&frame, config.marker_size_m));
                match encode_packet_into(&packet, Version::V2_7, &mut bytes) {
                    Ok(()) => {
                        // The clocks just before the send; the line is formatted after it.
                        let stamp = log.is_some().then(Stamp::now);
                        match data.send_to(&bytes, config.destination) {
                            Ok(_) => {
                                if let (Some(l), Some(s)) = (&mut log, stamp) {
                                    l.record(frame.frame_number, s);
                                }
                                sent.fetch_add(1, Ordering::Relaxed);
                                if let Ok(mut l) = latest.lock() {
                                    l.clone_from(&bytes);
                                }
                            }
                            Err(e) => tracing::warn!("Motive emulator: send failed: {e}"),
                        }
                    }
                    Err(e) => tracing::error!("Motive emulator: frame not encodable: {e}"),
                }
            }
            Err(ref e) if e.kind() == DeviceErrorKind::Disconnected => {
                tracing::info!("Motive emulator: tracker ended ({})", e.context());
                break;
            }
            Err(e) => tracing::warn!("Motive emulator: tracker failed: {e}"),
        }
        next += period;
        while !stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            if next <= now {
                // More than a period late (a slow tracker): restart the clock, no burst.
                if now - next > period {
                    next = now;
                }
                break;
            }
            std::thread::sleep((next - now).min(POLL));
        }
    }
    if let Some(l) = log {
        l.finish();
    }
}
