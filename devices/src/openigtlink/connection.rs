//! OpenIGTLink over TCP: a server Slicer connects to, and a client. The server accepts
//! only the peers its [`ServerLimits`] allow (addresses, how many at once); every refusal
//! is logged. A full server never locks the real Slicer out: a new connection from an
//! allowed address replaces the connection idle the longest (see
//! [`ServerLimits::max_peers`]), so neither a crowd of silent connections nor the half-open
//! one a crashed Slicer left behind keeps the restarted Slicer out. Connections carry TCP
//! keepalive: one whose host stopped answering is closed after about half a minute
//! of silence. Each connection has a reader thread that frames the stream by the header's body size,
//! rejects (and logs) bad messages without dropping the connection, answers GET_
//! requests from the last message sent under that type and name (STATUS NOT_FOUND when
//! there is none), and honours STT_/STP_ with an RTS_ answer (TDATA flows only after
//! STT_TDATA; its resolution is not honoured: TDATA goes out at the sender's rate).
//!
//! A receive [`Tap`] sees every framed message exactly as received (header included, also
//! the rejected and the answered ones), stamped when its last byte arrived. It is called by
//! the thread that drains the inbox, when it drains it, so a recording holds the messages
//! where the consumer took them.
//!
//! What a peer sent and the consumer has not drained yet is bounded
//! ([`ServerLimits::max_queued_bytes`]): a peer over it (a flood, a consumer that stopped
//! draining) is dropped, so no peer can make the process grow without limit.

use super::content::{Content, Request, RequestKind, Status, requested_type, status_code};
use super::error::IgtlError;
use super::message::{HEADER_SIZE, MAX_BODY_SIZE, Message, decode_message, encode_message};
use crate::record::{Channel, Tap};
use navtwin_core::sync::lock;
use socket2::{SockRef, TcpKeepalive};
use std::collections::{HashMap, HashSet};
use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the threads look at the stop flag.
const POLL: Duration = Duration::from_millis(20);
/// A peer that cannot take a message within this time is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Silence on a connection before TCP keepalive probes its peer.
const KEEPALIVE_IDLE: Duration = Duration::from_secs(10);
/// Time between keepalive probes (the system's probe count, 9 on Linux, closes a dead
/// peer's connection some 30 s after its last sign of life).
#[cfg(any(target_os = "linux", target_os = "macos", target_os = "windows"))]
const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(2);

/// A connected peer's id (unique within one server or client).
pub type Peer = u64;

/// Who may connect to a server and how much each peer may have waiting.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerLimits {
    /// Peer addresses accepted; empty: any peer that reaches the bound address.
    pub allowed_peers: Vec<IpAddr>,
    /// Peers connected at once. With that many connected, a new connection from an
    /// allowed address replaces the one **idle the longest**: the connection from which
    /// nothing has been received for the longest time (its accept counts as its last
    /// receive; the older connection on a tie). The replaced peer is closed and the
    /// replacement logged (a warning); Slicer sends only when something changes, so a
    /// connected but quiet Slicer can be the one replaced. 0 refuses every connection.
    pub max_peers: usize,
    /// Bytes a peer may have received and not yet drained by the consumer; a peer over it
    /// is dropped (and logged). Also bounds one message.
    pub max_queued_bytes: usize,
}

/// Default of [`ServerLimits::max_peers`]: a few Slicers (a live configuration names its
/// own, the lab's one).
pub const DEFAULT_MAX_PEERS: usize = 4;
/// Default of [`ServerLimits::max_queued_bytes`]: 1 MiB, some 6000 TRANSFORM messages.
pub const DEFAULT_MAX_QUEUED_BYTES: usize = 1 << 20;

impl Default for ServerLimits {
    /// Any address, [`DEFAULT_MAX_PEERS`], [`DEFAULT_MAX_QUEUED_BYTES`].
    fn default() -> Self {
        Self {
            allowed_peers: Vec::new(),
            max_peers: DEFAULT_MAX_PEERS,
            max_queued_bytes: DEFAULT_MAX_QUEUED_BYTES,
        }
    }
}

impl ServerLimits {
    /// Why a connection from `from` is refused, if it is (a full server makes room instead,
    /// see [`Self::max_peers`]).
    fn refusal(&self, from: IpAddr) -> Option<String> {
        if !self.allowed_peers.is_empty() && !self.allowed_peers.contains(&from) {
            return Some(format!("{from} is not in allowed_peers"));
        }
        (self.max_peers == 0).then(|| "max_peers = 0".to_owned())
    }
}

/// Message types a peer gets only after asking with STT_ (Slicer's tracking stream).
const OPT_IN_TYPES: [&str; 1] = ["TDATA"];

/// A connection's write side and the message types its peer started (STT_) or stopped
/// (STP_).
struct Conn {
    stream: TcpStream,
    started: HashSet<String>,
    stopped: HashSet<String>,
    /// Bytes of this peer's messages in the inbox, not yet drained.
    queued: usize,
    /// When the last bytes from this peer arrived (its accept until it sends).
    last_received: Instant,
}

impl Conn {
    /// Whether this peer is to get messages of this type.
    fn wants(&self, type_name: &str) -> bool {
        if OPT_IN_TYPES.contains(&type_name) {
            self.started.contains(type_name)
        } else {
            !self.stopped.contains(type_name)
        }
    }
}

/// What a reader thread passes to the inbox for one framed message.
struct Inbound {
    peer: Peer,
    /// The framed message's size (counted against the peer's queue until drained).
    size: usize,
    /// The bytes and their receive time, kept only while a tap is installed.
    raw: Option<(Instant, Vec<u8>)>,
    /// The message for the consumer (`None`: rejected, or a request already answered).
    message: Option<Message>,
}

/// State shared between the owner and the connection threads.
struct Shared {
    conns: Mutex<HashMap<Peer, Conn>>,
    /// Last message sent per (type, device name), to answer GET_ requests.
    latest: Mutex<HashMap<(String, String), Vec<u8>>>,
    stop: AtomicBool,
    next_peer: AtomicU64,
    tap: Mutex<Option<Tap>>,
    limits: ServerLimits,
    /// Connections refused at accept or dropped for their queue.
    refused: AtomicU64,
    /// Connections closed to make room for a newer one.
    replaced: AtomicU64,
}

impl Shared {
    fn new(limits: ServerLimits) -> Arc<Self> {
        Arc::new(Self {
            conns: Mutex::new(HashMap::new()),
            latest: Mutex::new(HashMap::new()),
            stop: AtomicBool::new(false),
            next_peer: AtomicU64::new(1),
            tap: Mutex::new(None),
            limits,
            refused: AtomicU64::new(0),
            replaced: AtomicU64::new(0),
        })
    }

    /// With `max_peers` connected, the connection idle the longest (see
    /// [`ServerLimits::max_peers`]), which a new one is to replace.
    fn idlest_if_full(&self) -> Option<Peer> {
        let conns = lock(&self.conns);
        if conns.len() < self.limits.max_peers {
            return None;
        }
        conns
            .iter()
            .min_by_key(|(peer, c)| (c.last_received, **peer))
            .map(|(peer, _)| *peer)
    }

    /// Closes `old`, replaced by `new` (connected from `from`). The new peer is added
    /// first, so the server is never without a peer in between.
    fn replace(&self, old: Peer, new: Peer, from: SocketAddr) {
        let idle = lock(&self.conns)
            .get(&old)
            .map(|c| c.last_received.elapsed().as_secs_f64());
        let Some(idle) = idle else {
            return; // Gone meanwhile: no one to replace.
        };
        self.replaced.fetch_add(1, Ordering::Relaxed);
        tracing::warn!(
            "OpenIGTLink: max_peers = {} reached: peer {old} (nothing received for \
             {idle:.1} s) replaced by peer {new} from {from}",
            self.limits.max_peers
        );
        self.drop_peer(old, "replaced by a newer connection");
    }

    /// Notes that bytes from `peer` arrived at `at`; false once the peer is gone.
    fn received(&self, peer: Peer, at: Instant) -> bool {
        if let Some(c) = lock(&self.conns).get_mut(&peer) {
            c.last_received = at;
            true
        } else {
            false
        }
    }

    /// Counts a message of `size` bytes into its peer's queue; false (and the peer dropped)
    /// when that puts the queue over the limit.
    fn enqueue(&self, peer: Peer, size: usize) -> bool {
        let max = self.limits.max_queued_bytes;
        let over = {
            let mut conns = lock(&self.conns);
            let Some(c) = conns.get_mut(&peer) else {
                return false;
            };
            c.queued = c.queued.saturating_add(size);
            (c.queued > max).then_some(c.queued)
        };
        if let Some(q) = over {
            self.refused.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                "OpenIGTLink: peer {peer} dropped: {q} bytes queued (max_queued_bytes = {max})"
            );
            self.drop_peer(peer, "queue over its limit");
            return false;
        }
        true
    }

    /// A drained message leaves its peer's queue.
    fn dequeue(&self, peer: Peer, size: usize) {
        if let Some(c) = lock(&self.conns).get_mut(&peer) {
            c.queued = c.queued.saturating_sub(size);
        }
    }

    /// Registers a connection and starts its reader; returns the peer id.
    fn add(
        self: &Arc<Self>,
        stream: TcpStream,
        inbox: Sender<Inbound>,
    ) -> Result<(Peer, JoinHandle<()>), IgtlError> {
        stream.set_nodelay(true)?;
        stream.set_write_timeout(Some(WRITE_TIMEOUT))?;
        stream.set_read_timeout(Some(POLL))?;
        let keepalive = TcpKeepalive::new().with_time(KEEPALIVE_IDLE);
        #[cfg(any(target_os = "linux", target_os = "macos", target_os = "windows"))]
        let keepalive = keepalive.with_interval(KEEPALIVE_INTERVAL);
        SockRef::from(&stream).set_tcp_keepalive(&keepalive)?;
        let reader = stream.try_clone()?;
        let peer = self.next_peer.fetch_add(1, Ordering::Relaxed);
        lock(&self.conns).insert(
            peer,
            Conn {
                stream,
                started: HashSet::new(),
                stopped: HashSet::new(),
                queued: 0,
                last_received: Instant::now(),
            },
        );
        let shared = self.clone();
        let handle = std::thread::spawn(move || shared.read_loop(peer, reader, &inbox));
        Ok((peer, handle))
    }

    fn drop_peer(&self, peer: Peer, why: &str) {
        if let Some(c) = lock(&self.conns).remove(&peer) {
            tracing::info!("OpenIGTLink: peer {peer} closed ({why})");
            let _ = c.stream.shutdown(Shutdown::Both);
        }
    }

    /// Sends encoded bytes to one peer; a peer whose socket fails is dropped.
    fn write(&self, conns: &mut HashMap<Peer, Conn>, peer: Peer, bytes: &[u8]) -> bool {
        let ok = conns
            .get_mut(&peer)
            .is_some_and(|c| c.stream.write_all(bytes).is_ok());
        if !ok && conns.remove(&peer).is_some() {
            tracing::warn!("OpenIGTLink: dropped peer {peer} (write failed)");
        }
        ok
    }

    /// Sends to every peer that has not stopped this type; returns how many took it.
    fn broadcast(&self, m: &Message) -> Result<usize, IgtlError> {
        self.broadcast_all(std::slice::from_ref(m))
    }

    /// Sends the messages, in order, to every peer that has not stopped their types: each
    /// peer gets the ones it wants in one write (one syscall, so a peer wakes once for a
    /// frame's transforms). Returns how many peers took at least one.
    fn broadcast_all(&self, ms: &[Message]) -> Result<usize, IgtlError> {
        let mut encoded = Vec::with_capacity(ms.len());
        for m in ms {
            let bytes = encode_message(m)?;
            let type_name = m.content.type_name().into_owned();
            lock(&self.latest).insert((type_name.clone(), m.device_name.clone()), bytes.clone());
            encoded.push((type_name, bytes));
        }
        let mut conns = lock(&self.conns);
        let peers: Vec<(Peer, Vec<u8>)> = conns
            .iter()
            .map(|(p, c)| {
                let mut out = Vec::new();
                for (type_name, bytes) in &encoded {
                    if c.wants(type_name) {
                        out.extend_from_slice(bytes);
                    }
                }
                (*p, out)
            })
            .filter(|(_, out)| !out.is_empty())
            .collect();
        Ok(peers
            .into_iter()
            .filter(|(p, out)| self.write(&mut conns, *p, out))
            .count())
    }

    fn send_to(&self, peer: Peer, m: &Message) -> Result<(), IgtlError> {
        let bytes = encode_message(m)?;
        let mut conns = lock(&self.conns);
        if self.write(&mut conns, peer, &bytes) {
            Ok(())
        } else {
            Err(IgtlError::Disconnected(format!("peer {peer}")))
        }
    }

    /// Answers a request; returns true when it was one (and so not for the inbox).
    fn answer(&self, peer: Peer, m: &Message) -> bool {
        let Content::Request(r) = &m.content else {
            return false;
        };
        let wanted = requested_type(&r.data_type).to_owned();
        match r.kind {
            RequestKind::Get => {
                let replies: Vec<Vec<u8>> = lock(&self.latest)
                    .iter()
                    .filter(|((t, d), _)| {
                        *t == wanted && (m.device_name.is_empty() || *d == m.device_name)
                    })
                    .map(|(_, b)| b.clone())
                    .collect();
                if replies.is_empty() {
                    let status = Message::new(
                        &m.device_name,
                        Content::Status(Status {
                            code: status_code::NOT_FOUND,
                            subcode: 0,
                            error_name: String::new(),
                            message: format!("no {wanted} sent under this name"),
                        }),
                    );
                    if let Err(e) = self.send_to(peer, &status) {
                        tracing::warn!("OpenIGTLink: NOT_FOUND not sent: {e}");
                    }
                }
                let mut conns = lock(&self.conns);
                for b in replies {
                    self.write(&mut conns, peer, &b);
                }
            }
            RequestKind::Start | RequestKind::Stop => {
                if let Some(c) = lock(&self.conns).get_mut(&peer) {
                    if r.kind == RequestKind::Stop {
                        c.started.remove(&wanted);
                        c.stopped.insert(wanted);
                    } else {
                        c.stopped.remove(&wanted);
                        c.started.insert(wanted);
                    }
                }
                let rts = Message::new(
                    &m.device_name,
                    Content::Request(Request {
                        kind: RequestKind::ReadyToSend,
                        data_type: r.data_type.clone(),
                        payload: vec![0],
                    }),
                );
                if let Err(e) = self.send_to(peer, &rts) {
                    tracing::warn!("OpenIGTLink: RTS_{} not sent: {e}", r.data_type);
                }
            }
            RequestKind::ReadyToSend => {}
        }
        true
    }

    /// Frames the byte stream of one connection until it closes or the owner stops.
    fn read_loop(&self, peer: Peer, mut stream: TcpStream, inbox: &Sender<Inbound>) {
        let mut buf: Vec<u8> = Vec::with_capacity(4096);
        let mut chunk = [0u8; 8192];
        while !self.stop.load(Ordering::Relaxed) {
            let read = stream.read(&mut chunk);
            let at = Instant::now();
            match read {
                Ok(0) => return self.drop_peer(peer, "peer closed"),
                Ok(n) => {
                    if !self.received(peer, at) {
                        return;
                    }
                    buf.extend_from_slice(&chunk[..n]);
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) =>
                {
                    if !lock(&self.conns).contains_key(&peer) {
                        return;
                    }
                    continue;
                }
                Err(e) => return self.drop_peer(peer, &e.to_string()),
            }
            let mut used = 0;
            while buf.len() - used >= HEADER_SIZE {
                let head = &buf[used..];
                let body_size = u64::from_be_bytes(std::array::from_fn(|i| head[42 + i]));
                if body_size > MAX_BODY_SIZE || body_size as usize > self.limits.max_queued_bytes {
                    // No way to find the next header: the stream cannot be resynchronised.
                    tracing::error!("OpenIGTLink: peer {peer} announced a {body_size}-byte body");
                    return self.drop_peer(peer, "unframeable stream");
                }
                let total = HEADER_SIZE + body_size as usize;
                if head.len() < total {
                    break;
                }
                let bytes = &head[..total];
                let message = match decode_message(bytes) {
                    Ok(m) => (!self.answer(peer, &m)).then_some(m),
                    Err(e) => {
                        tracing::warn!("OpenIGTLink: rejected message from peer {peer}: {e}");
                        None
                    }
                };
                let raw = lock(&self.tap).is_some().then(|| (at, bytes.to_vec()));
                if raw.is_some() || message.is_some() {
                    if !self.enqueue(peer, total) {
                        return;
                    }
                    let inbound = Inbound {
                        peer,
                        size: total,
                        raw,
                        message,
                    };
                    if inbox.send(inbound).is_err() {
                        return;
                    }
                }
                used += total;
            }
            buf.drain(..used);
        }
    }

    fn shutdown(&self) {
        self.stop.store(true, Ordering::Relaxed);
        for (_, c) in lock(&self.conns).drain() {
            let _ = c.stream.shutdown(Shutdown::Both);
        }
    }
}

/// The receiving side common to server and client.
struct Endpoint {
    shared: Arc<Shared>,
    inbox: Receiver<Inbound>,
    inbox_tx: Sender<Inbound>,
    threads: Vec<JoinHandle<()>>,
}

impl Endpoint {
    fn new(limits: ServerLimits) -> Self {
        let (inbox_tx, inbox) = channel();
        Self {
            shared: Shared::new(limits),
            inbox,
            inbox_tx,
            threads: Vec::new(),
        }
    }

    fn set_tap(&self, tap: Tap) {
        *lock(&self.shared.tap) = Some(tap);
    }

    /// Hands an inbound's bytes to the tap; returns its message, if it is for the consumer.
    fn consume(&self, tap: Option<&Tap>, inbound: Inbound) -> Option<(Peer, Message)> {
        self.shared.dequeue(inbound.peer, inbound.size);
        if let (Some(tap), Some((at, bytes))) = (tap, &inbound.raw) {
            tap(Channel::OpenIgtLink, *at, bytes);
        }
        inbound.message.map(|m| (inbound.peer, m))
    }

    fn drain(&self) -> Vec<(Peer, Message)> {
        let tap = lock(&self.shared.tap).clone();
        self.inbox
            .try_iter()
            .filter_map(|i| self.consume(tap.as_ref(), i))
            .collect()
    }

    fn recv_timeout(&self, timeout: Duration) -> Option<(Peer, Message)> {
        let tap = lock(&self.shared.tap).clone();
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let inbound = self.inbox.recv_timeout(left).ok()?;
            if let Some(m) = self.consume(tap.as_ref(), inbound) {
                return Some(m);
            }
        }
    }

    fn stop(&mut self) {
        self.shared.shutdown();
        for t in self.threads.drain(..) {
            if t.join().is_err() {
                tracing::error!("OpenIGTLink thread panicked");
            }
        }
    }
}

/// An OpenIGTLink server (Slicer connects to it as a client; port 18944 by default).
pub struct IgtlServer {
    endpoint: Endpoint,
    local: SocketAddr,
}

impl IgtlServer {
    /// Listens on `addr` (port 0 picks a free one) with the default [`ServerLimits`] (any
    /// address, four peers).
    pub fn bind(addr: SocketAddr) -> Result<Self, IgtlError> {
        Self::bind_with(addr, ServerLimits::default())
    }

    /// Listens on `addr`, accepting only the peers `limits` allow.
    pub fn bind_with(addr: SocketAddr, limits: ServerLimits) -> Result<Self, IgtlError> {
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        let local = listener.local_addr()?;
        let mut endpoint = Endpoint::new(limits);
        let (shared, tx) = (endpoint.shared.clone(), endpoint.inbox_tx.clone());
        endpoint.threads.push(std::thread::spawn(move || {
            let mut readers = Vec::new();
            while !shared.stop.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((stream, from)) => {
                        if let Some(why) = shared.limits.refusal(from.ip()) {
                            shared.refused.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!(
                                "OpenIGTLink: refused the connection from {from}: {why}"
                            );
                            let _ = stream.shutdown(Shutdown::Both);
                            continue;
                        }
                        let idlest = shared.idlest_if_full();
                        match stream
                            .set_nonblocking(false)
                            .map_err(IgtlError::from)
                            .and_then(|()| shared.add(stream, tx.clone()))
                        {
                            Ok((peer, h)) => {
                                tracing::info!("OpenIGTLink: peer {peer} connected from {from}");
                                readers.push(h);
                                if let Some(old) = idlest {
                                    shared.replace(old, peer, from);
                                }
                            }
                            Err(e) => {
                                tracing::warn!("OpenIGTLink: connection from {from} failed: {e}")
                            }
                        }
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(POLL),
                    Err(e) => tracing::warn!("OpenIGTLink: accept failed: {e}"),
                }
                readers.retain(|h: &JoinHandle<()>| !h.is_finished());
            }
            readers.into_iter().for_each(|h| {
                let _ = h.join();
            });
        }));
        Ok(Self { endpoint, local })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Number of connected peers.
    pub fn peer_count(&self) -> usize {
        lock(&self.endpoint.shared.conns).len()
    }

    /// Connections refused so far: at accept (an address not allowed, or `max_peers` 0)
    /// or dropped for their queue.
    pub fn refused_count(&self) -> u64 {
        self.endpoint.shared.refused.load(Ordering::Relaxed)
    }

    /// Connections closed so far to make room for a newer one, `max_peers` being reached
    /// (see [`ServerLimits::max_peers`]).
    pub fn replaced_count(&self) -> u64 {
        self.endpoint.shared.replaced.load(Ordering::Relaxed)
    }

    /// Sends to every connected peer that wants this type (all, except those that sent
    /// STP_ for it; for TDATA only those that sent STT_TDATA); returns how many took it.
    /// The message is also kept to answer GET_ requests.
    pub fn send(&self, m: &Message) -> Result<usize, IgtlError> {
        self.endpoint.shared.broadcast(m)
    }

    /// As [`IgtlServer::send`] for several messages, in order: each peer gets the ones it
    /// wants in one write. Returns how many peers took at least one.
    pub fn send_all(&self, ms: &[Message]) -> Result<usize, IgtlError> {
        self.endpoint.shared.broadcast_all(ms)
    }

    /// Sends to one peer.
    pub fn send_to(&self, peer: Peer, m: &Message) -> Result<(), IgtlError> {
        self.endpoint.shared.send_to(peer, m)
    }

    /// Everything received since the last call (requests already answered are not in it).
    pub fn drain(&self) -> Vec<(Peer, Message)> {
        self.endpoint.drain()
    }

    /// Installs a receive tap (see the module doc): from now on every message received is
    /// handed to it, as [`Channel::OpenIgtLink`], by the call that drains it.
    pub fn set_tap(&self, tap: Tap) {
        self.endpoint.set_tap(tap);
    }

    /// Waits up to `timeout` for the next message.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<(Peer, Message)> {
        self.endpoint.recv_timeout(timeout)
    }
}

impl Drop for IgtlServer {
    fn drop(&mut self) {
        self.endpoint.stop();
    }
}

/// An OpenIGTLink client (connects to Slicer's or PLUS's server).
pub struct IgtlClient {
    endpoint: Endpoint,
    peer: Peer,
}

impl IgtlClient {
    /// Connects within `timeout`.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, IgtlError> {
        let stream = TcpStream::connect_timeout(&addr, timeout)?;
        let mut endpoint = Endpoint::new(ServerLimits::default());
        let (peer, reader) = endpoint.shared.add(stream, endpoint.inbox_tx.clone())?;
        endpoint.threads.push(reader);
        Ok(Self { endpoint, peer })
    }

    /// True while the server is connected.
    pub fn is_connected(&self) -> bool {
        lock(&self.endpoint.shared.conns).contains_key(&self.peer)
    }

    /// Sends a message (kept to answer the server's GET_ requests).
    pub fn send(&self, m: &Message) -> Result<(), IgtlError> {
        self.send_all(std::slice::from_ref(m))
    }

    /// Sends several messages, in order, in one write.
    pub fn send_all(&self, ms: &[Message]) -> Result<(), IgtlError> {
        match self.endpoint.shared.broadcast_all(ms)? {
            0 if !self.is_connected() => Err(IgtlError::Disconnected("server closed".into())),
            _ => Ok(()),
        }
    }

    /// Everything received since the last call.
    pub fn drain(&self) -> Vec<Message> {
        self.endpoint.drain().into_iter().map(|(_, m)| m).collect()
    }

    /// Installs a receive tap, as [`IgtlServer::set_tap`].
    pub fn set_tap(&self, tap: Tap) {
        self.endpoint.set_tap(tap);
    }

    /// Waits up to `timeout` for the next message.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Message> {
        self.endpoint.recv_timeout(timeout).map(|(_, m)| m)
    }
}

impl Drop for IgtlClient {
    fn drop(&mut self) {
        self.endpoint.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::openigtlink::content::StringContent;
    use std::net::Ipv4Addr;

    fn server(limits: ServerLimits) -> IgtlServer {
        IgtlServer::bind_with((Ipv4Addr::LOCALHOST, 0).into(), limits).unwrap()
    }

    /// Waits (bounded) until `f` holds.
    fn eventually(what: &str, mut f: impl FnMut() -> bool) {
        let end = Instant::now() + Duration::from_secs(5);
        while !f() {
            assert!(Instant::now() < end, "{what}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// True when the server closed this connection (EOF or reset within the wait).
    fn closed_by_server(stream: &mut TcpStream) -> bool {
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut b = [0u8; 1];
        match stream.read(&mut b) {
            Ok(n) => n == 0,
            Err(e) => !matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut),
        }
    }

    fn text(n: usize) -> Message {
        Message::new(
            "Note",
            Content::String(StringContent {
                encoding: 3,
                text: "x".repeat(n),
            }),
        )
    }

    #[test]
    fn a_peer_not_in_allowed_peers_is_refused_at_accept() {
        let s = server(ServerLimits {
            allowed_peers: vec![IpAddr::V4(Ipv4Addr::new(127, 0, 0, 2))],
            ..ServerLimits::default()
        });
        let mut stranger = TcpStream::connect(s.local_addr()).unwrap();
        assert!(closed_by_server(&mut stranger));
        assert_eq!((s.peer_count(), s.refused_count()), (0, 1));
        // The same address allowed: accepted.
        let s = server(ServerLimits {
            allowed_peers: vec![IpAddr::V4(Ipv4Addr::LOCALHOST)],
            ..ServerLimits::default()
        });
        let _friend = TcpStream::connect(s.local_addr()).unwrap();
        eventually("the allowed peer is accepted", || s.peer_count() == 1);
        assert_eq!(s.refused_count(), 0);
    }

    #[test]
    fn a_peer_beyond_max_peers_replaces_the_one_idle_the_longest_not_the_oldest() {
        let s = server(ServerLimits {
            max_peers: 2,
            ..ServerLimits::default()
        });
        let mut oldest = TcpStream::connect(s.local_addr()).unwrap();
        eventually("the first peer is accepted", || s.peer_count() == 1);
        let mut quiet = TcpStream::connect(s.local_addr()).unwrap();
        eventually("the second peer is accepted", || s.peer_count() == 2);
        // The oldest connection speaks after the second was accepted: the second is now
        // the one idle the longest.
        oldest
            .write_all(&encode_message(&text(10)).unwrap())
            .unwrap();
        assert!(s.recv_timeout(Duration::from_secs(5)).is_some());
        let _newest = TcpStream::connect(s.local_addr()).unwrap();
        assert!(closed_by_server(&mut quiet), "the idlest peer is replaced");
        eventually("the newest peer takes its place", || {
            s.peer_count() == 2 && s.replaced_count() == 1
        });
        assert_eq!(s.refused_count(), 0);
        oldest
            .write_all(&encode_message(&text(10)).unwrap())
            .unwrap();
        assert!(
            s.recv_timeout(Duration::from_secs(5)).is_some(),
            "the active peer is still served"
        );
    }

    #[test]
    fn max_peers_zero_refuses_every_connection() {
        let s = server(ServerLimits {
            max_peers: 0,
            ..ServerLimits::default()
        });
        let mut peer = TcpStream::connect(s.local_addr()).unwrap();
        assert!(closed_by_server(&mut peer));
        assert_eq!(
            (s.peer_count(), s.refused_count(), s.replaced_count()),
            (0, 1, 0)
        );
    }

    #[test]
    fn a_peer_whose_undrained_messages_exceed_the_bound_is_dropped() {
        let s = server(ServerLimits {
            max_queued_bytes: 4096,
            ..ServerLimits::default()
        });
        let mut flood = TcpStream::connect(s.local_addr()).unwrap();
        eventually("the peer is accepted", || s.peer_count() == 1);
        // Under the bound and drained: kept.
        let small = encode_message(&text(1000)).unwrap();
        for _ in 0..3 {
            flood.write_all(&small).unwrap();
            eventually("a message arrives", || s.recv_timeout(POLL).is_some());
        }
        assert_eq!(s.peer_count(), 1);
        // Five undrained messages of ~1 kB: over 4096 bytes, dropped.
        for _ in 0..5 {
            flood.write_all(&small).unwrap();
        }
        eventually("the flooding peer is dropped", || s.peer_count() == 0);
        assert_eq!(s.refused_count(), 1);
        // One message larger than the bound: dropped too.
        let mut big = TcpStream::connect(s.local_addr()).unwrap();
        eventually("the next peer is accepted", || s.peer_count() == 1);
        big.write_all(&encode_message(&text(5000)).unwrap())
            .unwrap();
        eventually("the peer with the big message is dropped", || {
            s.peer_count() == 0
        });
    }
}
