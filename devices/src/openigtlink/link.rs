//! [`IgtlSlicerLink`]: the live [`SlicerLink`] over OpenIGTLink, as a server Slicer
//! connects to or as a client of Slicer's server. Each STATUS goes out twice: as STATUS
//! (Slicer's `IGTLStatus` node, which no panel shows) and as a STRING `CODE: message`
//! (a text node, shown in the OpenIGTLinkIF I/O list and the Data module).

use super::connection::{IgtlClient, IgtlServer, Peer, ServerLimits};
use super::content::{
    Content, Orientation, PointElement, Status, StringContent, TrackingElement, Transform,
    tracking_type,
};
use super::device_names::status_text_name;
use super::error::IgtlError;
use super::message::{Message, decode_message};
use crate::record::Tap;
use nalgebra::Point3;
use navtwin_core::{DeviceError, PeerId, Pose, Received, SlicerLink, SlicerMessage, TrackerFrame};
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// IANA MIBenum of UTF-8, the STRING encoding of the status text.
const UTF8_MIBENUM: u16 = 106;

/// Colour of sent points (yellow, opaque), as Slicer's markups default.
const POINT_RGBA: [u8; 4] = [255, 255, 0, 255];

/// The client side of a link: the connection, and how to get it back.
struct ClientSide {
    addr: SocketAddr,
    timeout: Duration,
    client: Option<IgtlClient>,
    /// Messages left in a lost connection's inbox, delivered by the next poll.
    pending: Vec<Message>,
    backoff: Duration,
    next_attempt: Instant,
    tap: Option<Tap>,
}

/// Longest wait between reconnection attempts of a client link.
const MAX_BACKOFF: Duration = Duration::from_secs(5);

impl ClientSide {
    /// The live connection, reconnecting (with exponential backoff) after a loss.
    fn current(&mut self) -> Result<&IgtlClient, DeviceError> {
        if let Some(lost) = self.client.take_if(|c| !c.is_connected()) {
            self.pending.extend(lost.drain());
        }
        if self.client.is_none() && Instant::now() >= self.next_attempt {
            match IgtlClient::connect(self.addr, self.timeout) {
                Ok(c) => {
                    if let Some(tap) = &self.tap {
                        c.set_tap(tap.clone());
                    }
                    self.client = Some(c);
                    self.backoff = self.timeout;
                }
                Err(e) => {
                    tracing::warn!("OpenIGTLink: reconnect to {} failed: {e}", self.addr);
                    self.next_attempt = Instant::now() + self.backoff;
                    self.backoff = (self.backoff * 2).min(MAX_BACKOFF);
                }
            }
        }
        self.client
            .as_ref()
            .ok_or_else(|| DeviceError::disconnected(format!("OpenIGTLink server {}", self.addr)))
    }

    /// Everything received, including what a lost connection had left.
    fn poll(&mut self) -> Result<Vec<Message>, DeviceError> {
        let fresh = self.current().map(IgtlClient::drain);
        let mut all = std::mem::take(&mut self.pending);
        match fresh {
            Ok(m) => all.extend(m),
            Err(e) if all.is_empty() => return Err(e),
            Err(_) => {}
        }
        Ok(all)
    }
}

/// The server side of a link: whether a Slicer was ever connected (its loss is then an
/// error of [`SlicerLink::poll`]).
struct ServerSide {
    server: IgtlServer,
    had_peer: bool,
}

impl ServerSide {
    /// Everything received; `Err` while no peer is connected after one was and nothing is
    /// left to deliver (what a peer sent before it left is delivered first).
    fn poll(&mut self) -> Result<Vec<(Peer, Message)>, DeviceError> {
        let received = self.server.drain();
        if self.server.peer_count() > 0 {
            self.had_peer = true;
        } else if self.had_peer && received.is_empty() {
            return Err(DeviceError::disconnected(format!(
                "Slicer lost: no OpenIGTLink peer connected to {}",
                self.server.local_addr()
            )));
        }
        Ok(received)
    }
}

enum Side {
    Server(ServerSide),
    Client(ClientSide),
}

/// A Slicer link over OpenIGTLink (header v1 by default, which every Slicer reads).
pub struct IgtlSlicerLink {
    side: Side,
    header_version: u16,
}

impl IgtlSlicerLink {
    /// Serves on `addr` (Slicer connects as a client) with the default [`ServerLimits`].
    pub fn serve(addr: SocketAddr) -> Result<Self, IgtlError> {
        Self::serve_with(addr, ServerLimits::default())
    }

    /// Serves on `addr`, accepting only the peers `limits` allow.
    pub fn serve_with(addr: SocketAddr, limits: ServerLimits) -> Result<Self, IgtlError> {
        Ok(Self {
            side: Side::Server(ServerSide {
                server: IgtlServer::bind_with(addr, limits)?,
                had_peer: false,
            }),
            header_version: 1,
        })
    }

    /// Connections the server refused (see [`IgtlServer::refused_count`]); 0 for a client.
    pub fn refused_count(&self) -> u64 {
        match &self.side {
            Side::Server(s) => s.server.refused_count(),
            Side::Client(_) => 0,
        }
    }

    /// Connects to a Slicer (or PLUS) server; after a loss it reconnects on the next call,
    /// with exponential backoff.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, IgtlError> {
        Ok(Self {
            side: Side::Client(ClientSide {
                addr,
                timeout,
                client: Some(IgtlClient::connect(addr, timeout)?),
                pending: Vec::new(),
                backoff: timeout,
                next_attempt: Instant::now(),
                tap: None,
            }),
            header_version: 1,
        })
    }

    /// Sends header version 2 (extended header, empty metadata) instead of 1.
    pub fn with_header_version(mut self, version: u16) -> Self {
        self.header_version = version;
        self
    }

    /// Installs a receive tap: every message received from Slicer (on this and, for a client
    /// link, every later connection) is handed to it exactly as received, by the
    /// [`SlicerLink::poll`] that delivers it.
    pub fn set_tap(&mut self, tap: Tap) {
        match &mut self.side {
            Side::Server(s) => s.server.set_tap(tap),
            Side::Client(c) => {
                if let Some(client) = &c.client {
                    client.set_tap(tap.clone());
                }
                c.tap = Some(tap);
            }
        }
    }

    /// The listening address of a server link.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.side {
            Side::Server(s) => Some(s.server.local_addr()),
            Side::Client(_) => None,
        }
    }

    /// Connected peers (a client link counts its server).
    pub fn peer_count(&self) -> usize {
        match &self.side {
            Side::Server(s) => s.server.peer_count(),
            Side::Client(c) => usize::from(c.client.as_ref().is_some_and(IgtlClient::is_connected)),
        }
    }

    fn message(&self, name: &str, content: Content) -> Message {
        let mut m = Message::new(name, content);
        if self.header_version == 2 {
            m.header_version = 2;
            m.metadata = Some(Vec::new());
        }
        m
    }

    fn send(&mut self, name: &str, content: Content) -> Result<(), DeviceError> {
        let m = self.message(name, content);
        self.send_all(&[m])
    }

    /// Sends the messages, in order, in one write to each peer.
    fn send_all(&mut self, ms: &[Message]) -> Result<(), DeviceError> {
        match &mut self.side {
            Side::Server(s) => s.server.send_all(ms).map(|_| ()).map_err(Into::into),
            Side::Client(c) => c.current()?.send_all(ms).map_err(Into::into),
        }
    }

    /// Streams the tracked bodies of a frame under their wire names: `bodies` pairs a
    /// rigid-body name with a transform name (e.g. ("Stylus", "StylusToTracker")). Each
    /// goes out as a TRANSFORM, and all together as one TDATA named `tracker_name` (which
    /// only peers that sent STT_TDATA get). Bodies not tracked in this frame are not sent
    /// (Slicer keeps their last pose). Returns how many bodies were sent.
    pub fn send_tracker_frame(
        &mut self,
        frame: &TrackerFrame,
        tracker_name: &str,
        bodies: &[(&str, &str)],
    ) -> Result<usize, DeviceError> {
        let mut elements = Vec::with_capacity(bodies.len());
        for (body, wire) in bodies {
            if let Some(b) = frame.body(body).filter(|b| b.tracking_valid) {
                self.send_transform(wire, &b.pose)?;
                elements.push(TrackingElement {
                    name: (*wire).to_owned(),
                    kind: tracking_type::SIX_DOF,
                    transform: Transform::from_pose(&b.pose),
                });
            }
        }
        let sent = elements.len();
        if sent > 0 {
            self.send(tracker_name, Content::TrackingData(elements))?;
        }
        Ok(sent)
    }
}

/// What [`SlicerLink::poll`] delivers for a message received as these bytes: `None` for a
/// message the codec rejects, a request (the link answers those itself) and what
/// [`slicer_message`] drops. A replay decodes recorded messages with it.
pub fn received_slicer_message(bytes: &[u8]) -> Option<SlicerMessage> {
    match decode_message(bytes) {
        Ok(Message {
            content: Content::Request(_),
            ..
        })
        | Err(_) => None,
        Ok(m) => slicer_message(m),
    }
}

/// What Slicer sent, as core's message; `None` (logged) for what navtwin does not use.
pub fn slicer_message(m: Message) -> Option<SlicerMessage> {
    let name = m.device_name;
    match m.content {
        Content::Transform(t) => match t.to_pose() {
            Ok(pose) => Some(SlicerMessage::Transform { name, pose }),
            Err(e) => {
                tracing::warn!("OpenIGTLink: transform {name:?} rejected: {e}");
                None
            }
        },
        Content::Position(p) => {
            let t = p.position.map(f64::from);
            let q = match p.orientation {
                Orientation::None => [0.0, 0.0, 0.0, 1.0],
                Orientation::Xyz(q) => {
                    let [x, y, z] = q.map(f64::from);
                    [x, y, z, (1.0 - x * x - y * y - z * z).max(0.0).sqrt()]
                }
                Orientation::Xyzw(q) => q.map(f64::from),
            };
            match Pose::from_position_quaternion(t, q) {
                Ok(pose) => Some(SlicerMessage::Transform { name, pose }),
                Err(e) => {
                    tracing::warn!("OpenIGTLink: position {name:?} rejected: {e}");
                    None
                }
            }
        }
        Content::Point(points) => {
            let points: Vec<Point3<f64>> = points
                .iter()
                .map(|e| Point3::from(e.position.map(f64::from)))
                .collect();
            if points.iter().all(|p| p.iter().all(|c| c.is_finite())) {
                Some(SlicerMessage::Points { name, points })
            } else {
                tracing::warn!("OpenIGTLink: points {name:?} rejected: non-finite");
                None
            }
        }
        Content::String(s) => Some(SlicerMessage::Text { name, text: s.text }),
        other => {
            tracing::debug!("OpenIGTLink: ignored {} from {name:?}", other.type_name());
            None
        }
    }
}

/// [`SlicerLink::poll`] of a server link fails (`DeviceError::Disconnected`) while no peer
/// is connected after one was: a lost Slicer, which the service holds on; it succeeds again
/// once a peer is back. A client link fails while it cannot reach its server.
impl SlicerLink for IgtlSlicerLink {
    fn send_transform(&mut self, name: &str, pose: &Pose) -> Result<(), DeviceError> {
        self.send(name, Content::Transform(Transform::from_pose(pose)))
    }

    /// One write to each peer for all of them (a frame's tracked transforms); none for none.
    fn send_transforms(&mut self, transforms: &[(&str, Pose)]) -> Result<(), DeviceError> {
        if transforms.is_empty() {
            return Ok(());
        }
        let ms: Vec<Message> = transforms
            .iter()
            .map(|(name, pose)| self.message(name, Content::Transform(Transform::from_pose(pose))))
            .collect();
        self.send_all(&ms)
    }

    fn send_points(&mut self, name: &str, points: &[Point3<f64>]) -> Result<(), DeviceError> {
        let elements = points
            .iter()
            .enumerate()
            .map(|(i, p)| PointElement {
                name: format!("{name}-{}", i + 1),
                group: "Landmark".into(),
                rgba: POINT_RGBA,
                position: [p.x as f32, p.y as f32, p.z as f32],
                diameter: 0.0,
                owner: String::new(),
            })
            .collect();
        self.send(name, Content::Point(elements))
    }

    /// The STATUS `name`, then the same as the STRING `CODE: message` (UTF-8) named
    /// [`status_text_name`] of `name` (`NavigationStatus`), so that the reason shows in
    /// Slicer.
    fn send_status(&mut self, name: &str, code: u16, message: &str) -> Result<(), DeviceError> {
        self.send(
            name,
            Content::Status(Status {
                code,
                subcode: 0,
                error_name: String::new(),
                message: message.to_owned(),
            }),
        )?;
        self.send(
            &status_text_name(name),
            Content::String(StringContent {
                encoding: UTF8_MIBENUM,
                text: format!("{code}: {message}"),
            }),
        )
    }

    fn poll(&mut self) -> Result<Vec<SlicerMessage>, DeviceError> {
        Ok(self.poll_from()?.into_iter().map(|r| r.message).collect())
    }

    /// A server link tags each message with its connection; a client link has one peer.
    fn poll_from(&mut self) -> Result<Vec<Received>, DeviceError> {
        let received: Vec<(Option<PeerId>, Message)> = match &mut self.side {
            Side::Server(s) => s
                .poll()?
                .into_iter()
                .map(|(peer, m)| (Some(PeerId(peer)), m))
                .collect(),
            Side::Client(c) => c.poll()?.into_iter().map(|m| (None, m)).collect(),
        };
        Ok(received
            .into_iter()
            .filter_map(|(peer, m)| slicer_message(m).map(|message| Received { peer, message }))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navtwin_core::DeviceErrorKind;
    use std::net::Ipv4Addr;

    fn until(what: &str, mut f: impl FnMut() -> bool) {
        let end = Instant::now() + Duration::from_secs(5);
        while !f() {
            assert!(Instant::now() < end, "{what}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn a_server_link_reports_its_slicer_lost_until_a_peer_is_back() {
        let mut link = IgtlSlicerLink::serve((Ipv4Addr::LOCALHOST, 0).into()).unwrap();
        let addr = link.local_addr().unwrap();
        // No Slicer yet: nothing lost.
        assert_eq!(link.poll(), Ok(vec![]));
        let slicer = IgtlClient::connect(addr, Duration::from_secs(2)).unwrap();
        until("Slicer connects", || link.peer_count() == 1);
        assert_eq!(link.poll(), Ok(vec![]));
        drop(slicer);
        until("the lost Slicer is noticed", || link.peer_count() == 0);
        assert!(matches!(link.poll(), Err(ref e) if e.kind() == DeviceErrorKind::Disconnected));
        assert!(link.poll().is_err(), "lost until a peer is back");
        let _back = IgtlClient::connect(addr, Duration::from_secs(2)).unwrap();
        until("Slicer reconnects", || link.peer_count() == 1);
        assert_eq!(link.poll(), Ok(vec![]));
    }
}
