//! NatNet client: command socket (ping, model definitions) and data socket (frames by
//! multicast or unicast), and [`NatNetTracker`], the live [`Tracker`] with reconnect,
//! backoff and a stale flag. An optional receive [`Tap`] sees every datagram Motive sends,
//! before it is decoded.
//!
//! Only Motive is listened to: a datagram on the command socket from another address than
//! Motive's command socket, or on the data socket from another host than Motive's
//! (`server_address`, also for multicast, whose source is the sender's own address), is
//! dropped before it is decoded or tapped, counted
//! ([`NatNetClient::foreign_datagrams`]) and its source logged once (a warning). A signal
//! interrupting a wait (`EINTR`) is not a socket failure: the wait goes on.

use super::arrival::{Received, StampedReceiver};
use super::codec::{FrameOfData, ModelDefs, Packet, Sender, decode_packet, encode_packet};
use super::error::NatNetError;
use super::mapping::{body_names, to_tracker_frame};
use super::protocol::{COMMAND_PORT, DATA_PORT, MULTICAST_GROUP, Version};
use crate::record::{Channel, Tap};
use navtwin_core::{DeviceError, Tracker, TrackerFrame};
use socket2::{Domain, Protocol, Socket, Type};
use std::collections::{HashMap, HashSet};
use std::io::ErrorKind;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::time::{Duration, Instant, SystemTime};

/// Largest UDP datagram.
const MAX_DATAGRAM: usize = 65_536;
/// Tracked-models-changed bit of the frame params: the tracker then asks for the model
/// definitions before mapping the frame.
pub const MODELS_CHANGED: u16 = 0x02;
/// Foreign sources named in the log per connection; datagrams from further ones are only
/// counted (a flood from spoofed addresses cannot grow the set without bound).
const MAX_LOGGED_SOURCES: usize = 32;

/// Where to find Motive and how to receive its frames.
#[derive(Debug, Clone, PartialEq)]
pub struct NatNetConfig {
    /// Motive's address (its command socket).
    pub server_address: Ipv4Addr,
    /// Motive's command port (1510).
    pub command_port: u16,
    /// The data port frames arrive on (1511).
    pub data_port: u16,
    /// The local interface to bind and to join the multicast group on.
    pub local_address: Ipv4Addr,
    /// The multicast group of the data stream; `None` for unicast.
    pub multicast_group: Option<Ipv4Addr>,
    /// How long a command waits for its answer, and `next_frame` for a frame.
    pub timeout: Duration,
    /// A tracker with no frame for this long reports itself stale.
    pub stale_after: Duration,
    /// First wait before reconnecting; doubled after each failure up to `max_backoff`.
    pub initial_backoff: Duration,
    /// Longest wait between reconnection attempts.
    pub max_backoff: Duration,
    /// Exposure-to-output latency reported in each frame (ms): NatNet 2.7 does not carry
    /// it, so it is the camera's (10 ms for the V100:R2).
    pub camera_latency_ms: f64,
    /// Nominal frame rate (Hz) of the Motive project (NatNet 2.7 does not carry it).
    pub frame_rate_hz: f64,
    /// How long before and after the frame expected next (the last one's arrival plus a
    /// period) the client polls the data socket instead of sleeping in it, so that a frame
    /// arriving then is read at once rather than after the host wakes a blocked thread
    /// (docs/latency.md); each frame costs up to twice this of one core. Zero: never polls.
    pub poll_window: Duration,
}

impl Default for NatNetConfig {
    /// Motive on this machine, multicast on 239.255.42.99, the lab's 100 fps and 10 ms.
    fn default() -> Self {
        Self {
            server_address: Ipv4Addr::LOCALHOST,
            command_port: COMMAND_PORT,
            data_port: DATA_PORT,
            local_address: Ipv4Addr::LOCALHOST,
            multicast_group: Some(MULTICAST_GROUP),
            timeout: Duration::from_millis(500),
            stale_after: Duration::from_millis(200),
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(5),
            camera_latency_ms: 10.0,
            frame_rate_hz: 100.0,
            poll_window: Duration::ZERO,
        }
    }
}

/// A connection to one Motive server.
pub struct NatNetClient {
    command: UdpSocket,
    data: UdpSocket,
    /// Reads the data socket with the kernel's receive stamps.
    stamps: StampedReceiver,
    /// When the datagram of the frame last returned reached this host (kernel stamp).
    arrived: Option<SystemTime>,
    /// When the next frame's datagram is due: the last one's arrival (its kernel stamp, or
    /// its read where there is none) plus a frame period.
    due: Option<Instant>,
    /// A frame period.
    period: Duration,
    /// [`NatNetConfig::poll_window`].
    poll_window: Duration,
    server: SocketAddr,
    timeout: Duration,
    sender: Sender,
    model: ModelDefs,
    buf: Vec<u8>,
    tap: Option<Tap>,
    foreign: Foreign,
}

impl std::fmt::Debug for NatNetClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NatNetClient")
            .field("server", &self.server)
            .field("sender", &self.sender)
            .field("tapped", &self.tap.is_some())
            .field("foreign", &self.foreign.dropped)
            .finish_non_exhaustive()
    }
}

/// The datagrams dropped because they did not come from Motive.
#[derive(Debug, Default)]
struct Foreign {
    dropped: u64,
    logged: HashSet<IpAddr>,
}

impl Foreign {
    /// Counts a datagram from `from` dropped on the `socket` socket of a client of `server`;
    /// the first from each source (up to [`MAX_LOGGED_SOURCES`]) is logged.
    fn drop_from(&mut self, from: SocketAddr, socket: &str, server: SocketAddr) {
        self.dropped += 1;
        if self.logged.len() < MAX_LOGGED_SOURCES && self.logged.insert(from.ip()) {
            tracing::warn!(
                "NatNet: dropped a datagram from {from} on the {socket} socket: not Motive \
                 ({server}); further ones from {} are only counted",
                from.ip()
            );
        }
    }
}

/// A read timeout (reported as `WouldBlock` on Unix, `TimedOut` on Windows).
fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

/// The sender block this client identifies itself with.
fn our_sender() -> Sender {
    Sender {
        app_name: "navtwin".into(),
        app_version: Version([0, 1, 0, 0]),
        natnet_version: Version::V2_7,
    }
}

fn data_socket(cfg: &NatNetConfig) -> Result<UdpSocket, NatNetError> {
    let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    socket.set_reuse_address(true)?;
    match cfg.multicast_group {
        Some(group) => {
            if !group.is_multicast() {
                return Err(NatNetError::Config(format!(
                    "{group} is not a multicast group"
                )));
            }
            // Binding the group itself receives only its traffic (Linux, macOS).
            #[cfg(unix)]
            let bind = group;
            #[cfg(not(unix))]
            let bind = Ipv4Addr::UNSPECIFIED;
            socket.bind(&SocketAddrV4::new(bind, cfg.data_port).into())?;
            socket.join_multicast_v4(&group, &cfg.local_address)?;
        }
        None => socket.bind(&SocketAddrV4::new(cfg.local_address, cfg.data_port).into())?,
    }
    let _ = socket.set_recv_buffer_size(1 << 20);
    Ok(socket.into())
}

impl NatNetClient {
    /// Opens the sockets, pings Motive (refusing a NatNet version this codec does not know)
    /// and fetches the model definitions.
    pub fn connect(cfg: &NatNetConfig) -> Result<Self, NatNetError> {
        Self::connect_tapped(cfg, None)
    }

    /// [`Self::connect`] with a receive tap that sees every datagram from the first ping
    /// response on: command-socket datagrams from Motive as [`Channel::NatNetCommand`],
    /// data-socket datagrams as [`Channel::NatNetData`].
    pub fn connect_tapped(cfg: &NatNetConfig, tap: Option<Tap>) -> Result<Self, NatNetError> {
        Self::connect_on(cfg, data_socket(cfg)?, tap)
    }

    /// [`Self::connect_tapped`] receiving frames on `data`, a socket bound already (its
    /// port, not `cfg.data_port`, is where Motive must send): a test's socket on port 0,
    /// whose port no other process can take between its binding and the first frame.
    pub fn connect_on(
        cfg: &NatNetConfig,
        data: UdpSocket,
        tap: Option<Tap>,
    ) -> Result<Self, NatNetError> {
        let command = UdpSocket::bind(SocketAddrV4::new(cfg.local_address, 0))?;
        let mut client = Self {
            command,
            stamps: StampedReceiver::new(&data)?,
            arrived: None,
            due: None,
            period: Duration::try_from_secs_f64(1.0 / cfg.frame_rate_hz).unwrap_or(Duration::ZERO),
            poll_window: cfg.poll_window,
            data,
            server: SocketAddrV4::new(cfg.server_address, cfg.command_port).into(),
            timeout: cfg.timeout,
            sender: our_sender(),
            model: ModelDefs::default(),
            buf: vec![0; MAX_DATAGRAM],
            tap,
            foreign: Foreign::default(),
        };
        client.sender = client.ping()?;
        client.sender.natnet_version.check_supported()?;
        client.model = client.request_model_defs()?;
        Ok(client)
    }

    /// The server's ping response (application, versions).
    pub fn server(&self) -> &Sender {
        &self.sender
    }

    /// The model definitions last received.
    pub fn model(&self) -> &ModelDefs {
        &self.model
    }

    /// The next datagram on the data socket, waiting up to `deadline`. Inside the poll window
    /// about the frame due next the socket is polled without sleeping; before it the thread
    /// sleeps until the window opens or a datagram comes (a high-resolution timer: see
    /// `StampedReceiver::wait_readable`), and after it, when nothing came, in the socket.
    fn wait_for_datagram(
        &mut self,
        deadline: Instant,
    ) -> Result<std::io::Result<Received>, NatNetError> {
        let window = self.poll_window;
        if let Some(due) = self.due.filter(|_| !window.is_zero()) {
            // Neither sleeps nor polls past the deadline: a silent tracker is told in time.
            let (open, close) = (
                due.checked_sub(window).unwrap_or(due).min(deadline),
                (due + window).min(deadline),
            );
            let now = Instant::now();
            if now < open {
                match self.stamps.wait_readable(&self.data, open - now) {
                    Ok(false) => {}
                    Ok(true) => return Ok(self.stamps.recv_from(&self.data, &mut self.buf, false)),
                    Err(e) => return Ok(Err(e)),
                }
            }
            while Instant::now() < close {
                match self.stamps.recv_from(&self.data, &mut self.buf, false) {
                    Err(e) if e.kind() == ErrorKind::WouldBlock => std::hint::spin_loop(),
                    got => return Ok(got),
                }
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(NatNetError::Timeout("no NatNet frame".into()));
        }
        self.data.set_read_timeout(Some(left))?;
        Ok(self.stamps.recv_from(&self.data, &mut self.buf, true))
    }

    /// When the datagram of the frame [`Self::receive_frame`] last returned reached this
    /// host: the kernel's receive stamp (Linux), `None` where there is none.
    pub fn arrival(&self) -> Option<SystemTime> {
        self.arrived
    }

    /// Datagrams dropped since connecting because they did not come from Motive: on the
    /// command socket from another address than its command socket, on the data socket
    /// from another host than `server_address` (neither decoded nor tapped).
    pub fn foreign_datagrams(&self) -> u64 {
        self.foreign.dropped
    }

    /// Hands the first `n` bytes of the receive buffer, just received, to the tap.
    fn tapped(&self, channel: Channel, n: usize) {
        if let Some(tap) = &self.tap {
            tap(channel, Instant::now(), &self.buf[..n]);
        }
    }

    /// Sends a command and waits for the first answer `accept` takes.
    fn command<T>(
        &mut self,
        request: &Packet,
        what: &str,
        mut accept: impl FnMut(Packet) -> Option<T>,
    ) -> Result<T, NatNetError> {
        let bytes = encode_packet(request, Version::V2_7)?;
        self.command.send_to(&bytes, self.server)?;
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(NatNetError::Timeout(format!(
                    "no {what} from {}",
                    self.server
                )));
            }
            self.command.set_read_timeout(Some(left))?;
            let n = match self.command.recv_from(&mut self.buf) {
                Ok((n, from)) if from == self.server => n,
                // Not Motive: neither decoded nor recorded.
                Ok((_, from)) => {
                    self.foreign.drop_from(from, "command", self.server);
                    continue;
                }
                Err(e) if is_timeout(&e) || e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(e.into()),
            };
            self.tapped(Channel::NatNetCommand, n);
            match decode_packet(&self.buf[..n], self.sender.natnet_version) {
                Ok(p) => {
                    if let Some(t) = accept(p) {
                        return Ok(t);
                    }
                }
                Err(e) => tracing::warn!("NatNet: undecodable answer from {}: {e}", self.server),
            }
        }
    }

    /// Pings the server and returns its sender block.
    pub fn ping(&mut self) -> Result<Sender, NatNetError> {
        let ping = Packet::Ping(Some(our_sender()));
        self.command(&ping, "ping response", |p| match p {
            Packet::PingResponse(s) => Some(s),
            _ => None,
        })
    }

    /// Asks for the model definitions.
    pub fn request_model_defs(&mut self) -> Result<ModelDefs, NatNetError> {
        self.command(&Packet::RequestModelDef, "model definitions", |p| match p {
            Packet::ModelDef(m) => Some(m),
            _ => None,
        })
    }

    /// Waits up to the configured timeout for a frame on the data socket and returns the
    /// newest one queued: the datagrams that arrived while the caller was busy are read
    /// without waiting, and only the last frame among them is returned (and handed to the
    /// tap; the older ones it replaces are neither used nor recorded). Model definitions
    /// arriving there replace the current ones. Datagrams from another host than Motive's
    /// are dropped (see [`Self::foreign_datagrams`]); the draining also ends at the
    /// deadline, so a flood cannot hold the caller.
    pub fn receive_frame(&mut self) -> Result<FrameOfData, NatNetError> {
        let deadline = Instant::now() + self.timeout;
        let mut newest: Option<Newest> = None;
        let mut skipped = 0u32;
        loop {
            let draining = newest.is_some();
            // Waits for the first datagram; then drains what is already queued, without waiting.
            let got = if draining {
                if Instant::now() >= deadline {
                    break;
                }
                self.stamps.recv_from(&self.data, &mut self.buf, false)
            } else {
                self.wait_for_datagram(deadline)?
            };
            let (n, arrived) = match got {
                Ok(r) if r.from.ip() == self.server.ip() => (r.n, r.arrived),
                Ok(r) => {
                    self.foreign.drop_from(r.from, "data", self.server);
                    continue;
                }
                Err(e) if is_timeout(&e) && draining => break,
                Err(e) if is_timeout(&e) || e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(e.into()),
            };
            match decode_packet(&self.buf[..n], self.sender.natnet_version) {
                Ok(Packet::FrameOfData(f)) => {
                    let bytes = self.tap.is_some().then(|| self.buf[..n].to_vec());
                    let read = Instant::now();
                    if newest
                        .replace(Newest {
                            frame: f,
                            bytes,
                            read,
                            arrived,
                        })
                        .is_some()
                    {
                        skipped += 1;
                    }
                }
                decoded => {
                    self.tapped(Channel::NatNetData, n);
                    match decoded {
                        Ok(Packet::ModelDef(m)) => self.model = m,
                        Ok(other) => {
                            tracing::debug!("NatNet: ignored {other:?} on the data socket")
                        }
                        Err(e) => tracing::warn!("NatNet: rejected datagram: {e}"),
                    }
                }
            }
        }
        let Some(Newest {
            frame,
            bytes,
            read: at,
            arrived,
        }) = newest
        else {
            return Err(NatNetError::Timeout("no NatNet frame".into()));
        };
        self.arrived = arrived;
        self.due = Some(arrival_instant(arrived).unwrap_or(at) + self.period);
        if skipped > 0 {
            tracing::debug!(
                skipped,
                frame = frame.frame_number,
                "NatNet: older queued frames skipped for the newest"
            );
        }
        if let (Some(tap), Some(bytes)) = (&self.tap, bytes) {
            tap(Channel::NatNetData, at, &bytes);
        }
        Ok(frame)
    }
}

/// The instant on [`Instant`]'s clock of a kernel stamp on [`SystemTime`]'s: now less the
/// stamp's age. `None` without a stamp, or for one in the future (the wall clock stepped
/// back).
fn arrival_instant(arrived: Option<SystemTime>) -> Option<Instant> {
    let age = SystemTime::now().duration_since(arrived?).ok()?;
    Instant::now().checked_sub(age)
}

/// The newest frame of a [`NatNetClient::receive_frame`] so far.
struct Newest {
    frame: FrameOfData,
    /// Its datagram, kept for the tap.
    bytes: Option<Vec<u8>>,
    /// When it was read.
    read: Instant,
    /// When its datagram reached this host (the kernel's stamp).
    arrived: Option<SystemTime>,
}

/// The live Motive tracker: connects lazily, reconnects with exponential backoff after a
/// silent period in which the server stops answering pings, and flags itself stale when
/// no frame came for `stale_after`.
#[derive(Debug)]
pub struct NatNetTracker {
    config: NatNetConfig,
    client: Option<NatNetClient>,
    names: HashMap<i32, String>,
    last_frame: Option<Instant>,
    backoff: Duration,
    next_attempt: Instant,
    tap: TapSlot,
    /// Foreign datagrams of the connections given up.
    foreign_before: u64,
    /// The data socket every connection receives on, when one was handed over bound
    /// ([`NatNetTracker::on_socket`]); `None`: each connection binds `config.data_port`.
    data: Option<UdpSocket>,
}

/// The tracker's tap, kept across reconnections.
#[derive(Default)]
struct TapSlot(Option<Tap>);

impl std::fmt::Debug for TapSlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}",
            if self.0.is_some() {
                "tapped"
            } else {
                "untapped"
            }
        )
    }
}

impl NatNetTracker {
    /// A tracker for this configuration; it connects on the first `next_frame`.
    pub fn new(config: NatNetConfig) -> Self {
        let backoff = config.initial_backoff;
        Self {
            config,
            client: None,
            names: HashMap::new(),
            last_frame: None,
            backoff,
            next_attempt: Instant::now(),
            tap: TapSlot::default(),
            foreign_before: 0,
            data: None,
        }
    }

    /// A tracker receiving frames on `data`, a socket bound already (see
    /// [`NatNetClient::connect_on`]); it keeps the socket across reconnections, so the port
    /// stays its own. It connects on the first `next_frame`.
    pub fn on_socket(config: NatNetConfig, data: UdpSocket) -> Self {
        Self {
            data: Some(data),
            ..Self::new(config)
        }
    }

    /// Installs a receive tap; it sees every datagram of this and every later connection
    /// (see [`NatNetClient::connect_tapped`]).
    pub fn set_tap(&mut self, tap: Tap) {
        if let Some(c) = self.client.as_mut() {
            c.tap = Some(tap.clone());
        }
        self.tap.0 = Some(tap);
    }

    /// A tracker connected now (ping answered, model definitions received).
    pub fn connect(config: NatNetConfig) -> Result<Self, NatNetError> {
        Self::new(config).connected()
    }

    /// [`Self::on_socket`], connected now.
    pub fn connect_on(config: NatNetConfig, data: UdpSocket) -> Result<Self, NatNetError> {
        Self::on_socket(config, data).connected()
    }

    fn connected(mut self) -> Result<Self, NatNetError> {
        let client = self.open()?;
        self.attach(client);
        Ok(self)
    }

    /// A connection: on the handed-over data socket, or binding `config.data_port`.
    fn open(&self) -> Result<NatNetClient, NatNetError> {
        let tap = self.tap.0.clone();
        match &self.data {
            Some(data) => NatNetClient::connect_on(&self.config, data.try_clone()?, tap),
            None => NatNetClient::connect_tapped(&self.config, tap),
        }
    }

    fn attach(&mut self, client: NatNetClient) {
        self.names = body_names(client.model());
        self.client = Some(client);
        self.backoff = self.config.initial_backoff;
    }

    /// True while a connection is up.
    pub fn is_connected(&self) -> bool {
        self.client.is_some()
    }

    /// True when no frame has come for `stale_after` (or none ever came).
    pub fn is_stale(&self) -> bool {
        self.last_frame
            .is_none_or(|t| t.elapsed() > self.config.stale_after)
    }

    /// The server's sender block, when connected.
    pub fn server(&self) -> Option<&Sender> {
        self.client.as_ref().map(NatNetClient::server)
    }

    /// Datagrams dropped because they did not come from Motive, over this tracker's
    /// connections (see [`NatNetClient::foreign_datagrams`]).
    pub fn foreign_datagrams(&self) -> u64 {
        self.foreign_before
            + self
                .client
                .as_ref()
                .map_or(0, NatNetClient::foreign_datagrams)
    }

    /// Gives the connection up (the next `next_frame` reconnects), keeping its count of
    /// foreign datagrams.
    fn disconnect(&mut self) {
        if let Some(c) = self.client.take() {
            self.foreign_before += c.foreign_datagrams();
        }
    }

    fn try_connect(&mut self) {
        match self.open() {
            Ok(c) => {
                tracing::info!("NatNet: connected to {}", c.server().app_name);
                self.attach(c);
            }
            Err(e) => {
                tracing::warn!(
                    "NatNet: connection failed ({e}); retry in {:?}",
                    self.backoff
                );
                self.next_attempt = Instant::now() + self.backoff;
                self.backoff = (self.backoff * 2).min(self.config.max_backoff);
            }
        }
    }
}

impl Tracker for NatNetTracker {
    fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
        let deadline = Instant::now() + self.config.timeout;
        while Instant::now() < deadline {
            let Some(client) = self.client.as_mut() else {
                let wait = self.next_attempt.saturating_duration_since(Instant::now());
                if wait.is_zero() {
                    self.try_connect();
                } else {
                    std::thread::sleep(
                        wait.min(deadline.saturating_duration_since(Instant::now())),
                    );
                }
                continue;
            };
            match client.receive_frame() {
                Ok(frame) => {
                    if frame.params & MODELS_CHANGED != 0
                        && let Ok(m) = client.request_model_defs()
                    {
                        self.names = body_names(&m);
                    }
                    self.last_frame = Some(Instant::now());
                    return Ok(to_tracker_frame(
                        &frame,
                        &self.names,
                        self.config.camera_latency_ms,
                    )?);
                }
                Err(NatNetError::Timeout(_)) => {
                    if client.ping().is_err() {
                        tracing::warn!("NatNet: server silent; reconnecting");
                        self.disconnect();
                    }
                    break;
                }
                Err(e) => {
                    tracing::warn!("NatNet: data socket failed ({e}); reconnecting");
                    self.disconnect();
                }
            }
        }
        Err(DeviceError::timeout(format!(
            "no NatNet frame within {:?}",
            self.config.timeout
        )))
    }

    fn frame_rate_hz(&self) -> f64 {
        self.config.frame_rate_hz
    }

    fn arrival(&self) -> Option<SystemTime> {
        self.client.as_ref().and_then(NatNetClient::arrival)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::{EmulatorConfig, MotiveEmulator};

    /// Frames numbered 1, 2, … at 100 fps.
    struct Counter(u64);

    impl Tracker for Counter {
        fn next_frame(&mut self) -> Result<TrackerFrame, DeviceError> {
            self.0 += 1;
            Ok(TrackerFrame {
                frame_number: self.0,
                timestamp_s: self.0 as f64 * 0.01,
                latency_ms: 0.0,
                rigid_bodies: vec![],
                unlabelled: vec![],
            })
        }
        fn frame_rate_hz(&self) -> f64 {
            100.0
        }
    }

    #[test]
    fn the_newest_queued_frame_is_returned_not_the_oldest() {
        let data = navtwin_testkit::ports::udp_socket().unwrap();
        let data_port = data.local_addr().unwrap().port();
        let motive = MotiveEmulator::start(
            Box::new(Counter(0)),
            vec![],
            EmulatorConfig {
                command_port: 0,
                destination: SocketAddrV4::new(Ipv4Addr::LOCALHOST, data_port),
                ..EmulatorConfig::default()
            },
        )
        .unwrap();
        let mut tracker = NatNetTracker::connect_on(
            NatNetConfig {
                command_port: motive.command_address().port(),
                data_port,
                multicast_group: None,
                ..NatNetConfig::default()
            },
            data,
        )
        .unwrap();
        let first = tracker.next_frame().unwrap().frame_number;
        // The service busy for 200 ms: some 20 frames queue up on the socket.
        std::thread::sleep(Duration::from_millis(200));
        let sent = motive.frames_sent();
        let next = tracker.next_frame().unwrap().frame_number;
        assert!(
            next + 3 >= sent && next > first + 10,
            "frame {next} after {first}, {sent} sent: the backlog was not skipped"
        );
    }
}
